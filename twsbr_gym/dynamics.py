"""Equations of motion of the wheeled inverted pendulum driven by two DC motors, and RK4.

State ``(x, x_dot, theta, theta_dot)``: axle position [m] (positive forward), its velocity [m/s],
body tilt from upright [rad] (**positive when the top leans forward, towards +x**; the paper's
tilt is the negative of this) and its rate [rad/s]. Input: motor voltage ``Va`` [V], the same on
both motors. ``force`` [N] is the total horizontal external force (positive towards +x) and
``force_moment`` [N m] the sum of ``F_i Z_i`` over the forces applied at heights ``Z_i`` along the
body, so that a force ``F`` at the top contributes ``force = F`` and ``force_moment = 2 l F`` and a
force at the axle ``force = Fa``, ``force_moment = 0``. Both are held over one integration step.

One set of formulas serves every path: `make_dynamics` closes them over ``sin`` and ``cos``,
so `SCALAR` (``math``, for one env on Python floats), `BATCHED` (``numpy``, one array of
length ``n_envs`` per state component) and the numba kernel in [`twsbr_gym.kernels`][twsbr_gym.kernels] all step
the very same code.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from twsbr_gym.params import PlantConstants, PlantParams, derive

__all__ = [
    "Dynamics",
    "make_dynamics",
    "SCALAR",
    "BATCHED",
    "linearize",
    "linearization",
    "affine_split",
    "mechanical_energy",
    "motor_power",
    "static_tilt_limit",
]


class Dynamics(NamedTuple):
    """The physics closed over one pair of trig functions."""

    accel: Callable[..., tuple[Any, Any]]
    affine_split: Callable[..., tuple[Any, Any, Any, Any]]
    rk4_step: Callable[..., tuple[Any, Any, Any, Any]]
    advance: Callable[..., tuple[Any, Any, Any, Any]]


def make_dynamics(
    sin: Callable[[Any], Any], cos: Callable[[Any], Any], jit: Callable[[Callable[..., Any]], Callable[..., Any]] | None = None
) -> Dynamics:
    """``accel``, ``affine_split``, ``rk4_step`` and ``advance`` on ``sin``/``cos`` (compiled by ``jit`` if given)."""
    wrap = jit if jit is not None else (lambda f: f)

    @wrap
    def accel(x_dot, theta, theta_dot, voltage, force, force_moment, c):
        """``(x_ddot, theta_ddot)`` [m/s^2, rad/s^2] of the full (or simplified) motor model."""
        s = sin(theta)
        co = cos(theta)
        omega = x_dot / c.r - c.coupling * theta_dot  # motor speed relative to the body [rad/s]
        t2 = c.a * (voltage - c.Ke * omega)  # torque of both motors on the wheels [N m]
        f_x = t2 / c.r + c.mL * theta_dot * theta_dot * s + force
        f_th = c.mL * c.g * s - t2 + force_moment * co
        m12 = c.mL * co
        det = c.beta * c.J - m12 * m12  # >= beta J - mL^2 > 0
        return (c.J * f_x - m12 * f_th) / det, (c.beta * f_th - m12 * f_x) / det

    @wrap
    def affine_split(x_dot, theta, theta_dot, force, force_moment, c):
        """The plant is affine in ``Va``: ``x_ddot = f_x + b_x Va``, ``theta_ddot = f_th + b_th Va``;
        ``(f_x, f_th, b_x, b_th)`` from ``accel(s, 0)`` and ``accel(s, 1) - accel(s, 0)``."""
        f_x, f_th = accel(x_dot, theta, theta_dot, 0.0, force, force_moment, c)
        g_x, g_th = accel(x_dot, theta, theta_dot, 1.0, force, force_moment, c)
        return f_x, f_th, g_x - f_x, g_th - f_th

    @wrap
    def rk4_step(x, x_dot, theta, theta_dot, voltage, force, force_moment, c, dt):
        """One classical RK4 step of length ``dt`` [s], voltage and forces held (zero-order hold)."""
        h = 0.5 * dt
        a1x, a1t = accel(x_dot, theta, theta_dot, voltage, force, force_moment, c)
        xd2 = x_dot + h * a1x
        td2 = theta_dot + h * a1t
        a2x, a2t = accel(xd2, theta + h * theta_dot, td2, voltage, force, force_moment, c)
        xd3 = x_dot + h * a2x
        td3 = theta_dot + h * a2t
        a3x, a3t = accel(xd3, theta + h * td2, td3, voltage, force, force_moment, c)
        xd4 = x_dot + dt * a3x
        td4 = theta_dot + dt * a3t
        a4x, a4t = accel(xd4, theta + dt * td3, td4, voltage, force, force_moment, c)
        w = dt / 6.0
        return (
            x + w * (x_dot + 2.0 * xd2 + 2.0 * xd3 + xd4),
            x_dot + w * (a1x + 2.0 * a2x + 2.0 * a3x + a4x),
            theta + w * (theta_dot + 2.0 * td2 + 2.0 * td3 + td4),
            theta_dot + w * (a1t + 2.0 * a2t + 2.0 * a3t + a4t),
        )

    @wrap
    def advance(x, x_dot, theta, theta_dot, voltage, force, force_moment, c, dt, substeps):
        """``substeps`` RK4 steps covering one control period ``dt`` [s]."""
        h = dt / substeps
        for _ in range(substeps):
            x, x_dot, theta, theta_dot = rk4_step(x, x_dot, theta, theta_dot, voltage, force, force_moment, c, h)
        return x, x_dot, theta, theta_dot

    return Dynamics(accel, affine_split, rk4_step, advance)


SCALAR = make_dynamics(math.sin, math.cos)
"""The physics on Python floats (one env: numpy at n = 1 is ~20x slower)."""

BATCHED = make_dynamics(np.sin, np.cos)
"""The physics on numpy arrays, one array of shape ``(n_envs,)`` per state component."""


def affine_split(
    x_dot: Any, theta: Any, theta_dot: Any, c: PlantConstants, force: Any = 0.0, force_moment: Any = 0.0
) -> tuple[Any, Any, Any, Any]:
    """`Dynamics.affine_split` on numpy arrays: ``(f_x, f_th, b_x, b_th)``."""
    return BATCHED.affine_split(x_dot, theta, theta_dot, force, force_moment, c)


def linearize(
    params: PlantParams | None = None, payload_mass: float = 0.0, payload_position: float = 1.0, simplified_motor: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Analytic linearisation ``s_dot = A s + B Va`` at upright rest, state ``(x, x_dot, theta, theta_dot)``."""
    return linearization(derive(params or PlantParams(), payload_mass, payload_position, simplified_motor))


def linearization(c: PlantConstants) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` at upright rest of the plant of derived constants ``c`` (floats): the one
    linearisation, of the nominal plant (`linearize`) or of an episode's true plant."""
    d0 = c.beta * c.J - c.mL**2
    b2 = c.a * (c.J + c.mL * c.r) / (c.r * d0)
    b4 = -c.a * (c.beta * c.r + c.mL) / (c.r * d0)
    a_mat = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, -c.Ke / c.r * b2, -(c.mL**2) * c.g / d0, c.coupling * c.Ke * b2],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, -c.Ke / c.r * b4, c.beta * c.mL * c.g / d0, c.coupling * c.Ke * b4],
        ]
    )
    return a_mat, np.array([0.0, b2, 0.0, b4])


def mechanical_energy(x_dot: Any, theta: Any, theta_dot: Any, c: PlantConstants) -> Any:
    """Kinetic plus potential energy [J] (potential zero at the axle height)."""
    return (
        0.5 * c.beta * x_dot**2 + c.mL * np.cos(theta) * x_dot * theta_dot + 0.5 * c.J * theta_dot**2 + c.mL * c.g * np.cos(theta)
    )


def motor_power(x_dot: Any, theta_dot: Any, voltage: Any, c: PlantConstants) -> Any:
    """Mechanical power [W] the two motors deliver, ``T2 * omega``."""
    omega = x_dot / c.r - c.coupling * theta_dot
    return c.a * (voltage - c.Ke * omega) * omega


def static_tilt_limit(
    max_voltage: float, params: PlantParams | None = None, payload_mass: float = 0.0, payload_position: float = 1.0
) -> float:
    """Largest tilt [rad] from rest at which full voltage still stops the tilt from growing.

    Root of ``beta mL g sin(theta) = a Vmax (beta + mL cos(theta) / r)``.
    """
    from scipy.optimize import brentq

    c = derive(params or PlantParams(), payload_mass, payload_position)

    def gap(th: float) -> float:
        return c.beta * c.mL * c.g * math.sin(th) - c.a * max_voltage * (c.beta + c.mL * math.cos(th) / c.r)

    return float(brentq(gap, 0.0, math.pi / 2))
