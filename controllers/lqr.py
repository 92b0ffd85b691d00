"""LQR baseline: ``Va = G (s - s_ref)``, ``G = -K`` from the continuous Riccati equation on the
linearisation of the nominal plant; ``s_ref = [x_ref, x_ref_dot, 0, 0]``."""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.controllers.base import ParameterSpace, Policy
from twsbr_gym.controllers.presets import preset_params
from twsbr_gym.controllers.registry import Family, builder, register_family
from twsbr_gym.dynamics import linearize
from twsbr_gym.params import MAX_VOLTAGE, PlantParams

__all__ = ["LQR", "lqr_gain"]


def lqr_gain(
    q: Any = (300.0, 0.0, 10.0, 0.0),
    r: float = 1.0,
    params: PlantParams | None = None,
    payload_mass: float = 0.0,
    payload_position: float = 1.0,
) -> np.ndarray:
    """``G`` [V/m, V s/m, V/rad, V s/rad] with ``Va = G (s - s_ref)``."""
    from scipy.linalg import solve_continuous_are  # imported here: 0.2 s that most commands never need

    a, b = linearize(params or PlantParams(), payload_mass, payload_position)
    qm = np.diag(np.asarray(q, dtype=float))
    if r <= 0:
        raise ValueError(f"LQR r must be > 0, got {r}")
    try:
        p = solve_continuous_are(a, b[:, None], qm, np.array([[r]]))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"no stabilising LQR solution for Q = diag({list(q)}), R = {r}: {exc}") from None
    return -(b[None, :] @ p).ravel() / r


class LQR(Policy):
    """Linear-quadratic regulator; tunable parameters are the diagonal of ``Q`` (``R`` fixed)."""

    name = "lqr"
    space = ParameterSpace(
        names=("q_x", "q_x_dot", "q_theta", "q_theta_dot"),
        units=("1/m^2", "s^2/m^2", "1/rad^2", "s^2/rad^2"),
        lower=(0.01, 0.0, 0.0, 0.0),
        upper=(1000.0, 1000.0, 1000.0, 1000.0),
        defaults=preset_params("lqr"),
    )

    def __init__(
        self,
        params: Any = None,
        max_voltage: float = MAX_VOLTAGE,
        strict: bool = True,
        r: float = 1.0,
        plant: PlantParams | None = None,
    ):
        super().__init__(self.space.defaults if params is None else params, max_voltage, strict)
        self.r = float(r)
        self.plant = plant
        self.gain = np.stack([lqr_gain(row, self.r, plant) for row in self.theta])  # (rows, 4)

    law_name = "lqr"

    def options(self):
        return {"r": self.r, "plant": self.plant}

    def law_params(self):
        return self.gain

    def describe(self):
        return {**super().describe(), "gain": self.gain[0].tolist(), "r": self.r}


def lqr_law_params(theta: np.ndarray, phi: float | None = None, r: float = 1.0) -> np.ndarray:
    """The law's rows: the gain ``G`` of each row of Q weights (``phi`` unused)."""
    return np.stack([lqr_gain(row, r) for row in theta])


register_family(
    Family(
        "lqr",
        "lqr",
        "lqr",
        "LQR",
        LQR.space,
        builder(LQR, takes_phi=False),
        law_name="lqr",
        law_params=lqr_law_params,
        takes_phi=False,
    )
)
