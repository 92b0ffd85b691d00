"""SFSMC, the paper's proposal: state feedback in place of the equivalent control, plus switching.

``s_x = lambda_x e_x + e_x_dot`` and
``Va = K1 (x - x_ref) + K2 (x_dot - x_ref_dot) + K3 theta + K4 theta_dot - k_x sat(s_x / phi)``
(docs/controllers.md: with ``K >= 0`` and the **minus** sign the switching term reinforces
the non-minimum-phase position feedback). Model-free: it needs no plant."""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.controllers.base import ParameterSpace, Policy, errors
from twsbr_gym.controllers.presets import preset_params
from twsbr_gym.controllers.registry import Family, builder, register_family
from twsbr_gym.dynamics import linearize
from twsbr_gym.params import MAX_VOLTAGE

__all__ = ["SFSMC", "SFSMC_SPACE", "STATE_FEEDBACK_SPACE", "linear_stability_gap"]

SFSMC_SPACE = ParameterSpace(
    names=("K1", "K2", "K3", "K4", "lambda_x", "k_x"),
    units=("V/m", "V s/m", "V/rad", "V s/rad", "1/s", "V"),
    lower=(0.0, 0.0, 0.0, 0.0, 0.1, 0.0),
    upper=(100.0, 100.0, 600.0, 150.0, 10.0, 50.0),
    defaults=preset_params("sfsmc"),
)

STATE_FEEDBACK_SPACE = ParameterSpace(
    names=SFSMC_SPACE.names[:4],
    units=SFSMC_SPACE.units[:4],
    lower=SFSMC_SPACE.lower[:4],
    upper=SFSMC_SPACE.upper[:4],
    defaults=SFSMC_SPACE.defaults[:4],
)


class SFSMC(Policy):
    """State-feedback sliding-mode controller.

    Args:
        params: ``[K1, K2, K3, K4, lambda_x, k_x]`` (or 4 gains with ``switching=False``), one row
            or one row per observation.
        phi: boundary layer [m/s] (1 by default).
        switching: False gives the pure state-feedback ablation (``k_x = 0``, 4 parameters).
    """

    name = "sfsmc"

    def __init__(
        self, params: Any = None, max_voltage: float = MAX_VOLTAGE, strict: bool = True, phi: float = 1.0, switching: bool = True
    ):
        self.switching = bool(switching)
        self.space = SFSMC_SPACE if self.switching else STATE_FEEDBACK_SPACE
        if not phi > 0:
            raise ValueError(f"phi must be > 0, got {phi}")
        self.phi = float(phi)
        self.boundary_layer = self.phi
        super().__init__(self.space.defaults if params is None else params, max_voltage, strict)

    def options(self):
        return {"phi": self.phi, "switching": self.switching}

    def _lam(self) -> Any:
        return self.column(4) if self.switching else 0.0

    def sliding_variable(self, obs):
        arr, single = self._obs(obs)
        e_x, e_xd, *_ = errors(arr)
        s = self._lam() * e_x + e_xd
        return s[0] if single else s

    law_name = "state_feedback_smc"

    def law_params(self):
        return (sfsmc_law_params if self.switching else state_feedback_law_params)(self.theta, self.phi)


def sfsmc_law_params(theta: np.ndarray, phi: float) -> np.ndarray:
    """The law's rows ``K1..K4, lambda_x, k_x, phi``."""
    return np.column_stack([theta, np.full(theta.shape[0], phi)])


def state_feedback_law_params(theta: np.ndarray, phi: float) -> np.ndarray:
    """The ablation's rows: ``K1..K4`` with ``lambda_x = k_x = 0``."""
    rows = theta.shape[0]
    return np.column_stack([theta, np.zeros(rows), np.zeros(rows), np.full(rows, phi)])


for _name, _switching, _space, _rows, _label in (
    ("sfsmc", True, SFSMC_SPACE, sfsmc_law_params, "SFSMC"),
    ("sfsmc:nosw", False, STATE_FEEDBACK_SPACE, state_feedback_law_params, "SFSMC k_x=0"),
):
    register_family(
        Family(
            _name,
            "sfsmc",
            "sfsmc-sw" if _switching else "sfsmc-nosw",
            _label,
            _space,
            builder(SFSMC, switching=_switching),
            law_name="state_feedback_smc",
            law_params=_rows,
            switching=_switching,
            default=_switching,
        )
    )


def linear_stability_gap(k: np.ndarray) -> float:
    """Largest real part of the closed-loop poles of ``A + B K`` for state feedback ``K``."""
    a, b = linearize()
    return float(np.max(np.linalg.eigvals(a + np.outer(b, k)).real))
