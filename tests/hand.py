"""Hand calculations the tests hold the code to: written out here, independently of the package."""

from __future__ import annotations

import math

import numpy as np


def hand_acceleration(c, x_dot, theta, theta_dot, voltage, force, moment):
    """The equations of motion of docs/model.md, solved as a 2 x 2 linear system."""

    torque = c.a * (voltage - c.Ke * (x_dot / c.r - c.coupling * theta_dot))
    mass = np.array([[c.beta, c.mL * math.cos(theta)], [c.mL * math.cos(theta), c.J]])
    rhs = np.array(
        [
            torque / c.r + c.mL * theta_dot**2 * math.sin(theta) + force,
            c.mL * c.g * math.sin(theta) - torque + moment * math.cos(theta),
        ]
    )
    return np.linalg.solve(mass, rhs)
