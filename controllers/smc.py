"""The paper's classic sliding-mode controller, in three variants (docs/controllers.md).

Surfaces ``s_x = lambda_x e_x + e_x_dot`` and ``s_th = lambda_th e_th + e_th_dot``; the nominal
plant is affine in ``Va``: ``x_ddot = f_x + b_x Va``, ``theta_ddot = f_th + b_th Va`` with
``f, b`` from [`twsbr_gym.dynamics.affine_split`][twsbr_gym.dynamics.affine_split] on the **nominal** plant given here.

* ``decoupled`` (default): ``Va = -u_x + u_th`` with
  ``u_x = (lambda_x e_x_dot + x_ref_ddot - f_x + k_x sat(s_x/phi)) / b_x`` and
  ``u_th = (lambda_th e_th_dot - f_th + k_th sat(s_th/phi)) / b_th``: the paper's structure with
  the position channel's sign corrected for the non-minimum-phase dynamics. Honestly: not a
  rigorous sliding design; inside the boundary layer it is a high-gain state feedback.
* ``printed``: ``Va = u_x + u_th`` exactly as printed. It cannot work on this model (its position
  channel pushes towards the target, the minimum-phase sign) and the robot falls.
* ``aggregated``: one surface ``S = alpha s_x + s_th``,
  ``Va = (alpha (lambda_x e_x_dot + x_ref_ddot - f_x) + (lambda_th e_th_dot - f_th) + k sat(S/phi))
  / (alpha b_x + b_th)``; sliding dynamics stable iff ``0 < alpha < 2.8155`` and
  ``lambda_th > lambda_x``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.controllers.base import ParameterSpace, Policy, errors, nominal_plant
from twsbr_gym.controllers.presets import preset_params
from twsbr_gym.controllers.registry import Family, builder, register_family
from twsbr_gym.dynamics import affine_split, linearize
from twsbr_gym.params import MAX_VOLTAGE, PlantParams

__all__ = ["SMC", "SMC_SPACES", "VARIANTS", "aggregated_alpha_limit", "aggregated_sliding_poles"]

_DECOUPLED = ParameterSpace(
    names=("lambda_x", "lambda_th", "k_x", "k_th"),
    units=("1/s", "1/s", "m/s^2", "rad/s^2"),
    lower=(0.1, 0.1, 0.0, 0.0),
    upper=(10.0, 10.0, 50.0, 50.0),
    defaults=preset_params("smc"),
)
_PRINTED = ParameterSpace(
    names=_DECOUPLED.names,
    units=_DECOUPLED.units,
    lower=_DECOUPLED.lower,
    upper=_DECOUPLED.upper,
    defaults=preset_params("smc", "paper-mpso"),
)
_AGGREGATED = ParameterSpace(
    names=("lambda_x", "lambda_th", "alpha", "k"),
    units=("1/s", "1/s", "rad/m", "rad/s^2"),
    lower=(0.1, 0.1, 0.05, 0.0),
    upper=(10.0, 50.0, 2.5, 50.0),
    defaults=preset_params("smc", "aggregated"),
)
SMC_SPACES = {"decoupled": _DECOUPLED, "printed": _PRINTED, "aggregated": _AGGREGATED}
VARIANTS = tuple(SMC_SPACES)


class SMC(Policy):
    """Sliding-mode controller; ``variant`` is ``decoupled``, ``printed`` or ``aggregated``.

    Args:
        params: the variant's parameters (see ``SMC_SPACES``), one row or one per observation.
        phi: boundary layer (1 m/s and rad/s). plant: the nominal plant the law believes in.
    """

    name = "smc"

    def __init__(
        self,
        params: Any = None,
        max_voltage: float = MAX_VOLTAGE,
        strict: bool = True,
        variant: str = "decoupled",
        phi: float = 1.0,
        plant: PlantParams | None = None,
        payload_mass: float = 0.0,
        payload_position: float = 1.0,
    ):
        if variant not in SMC_SPACES:
            raise ValueError(f"unknown SMC variant {variant!r}; allowed: {list(VARIANTS)}")
        self.variant = variant
        self.space = SMC_SPACES[variant]
        if not phi > 0:
            raise ValueError(f"phi must be > 0, got {phi}")
        self.phi = float(phi)
        self.boundary_layer = self.phi
        self.nominal = nominal_plant(plant, payload_mass, payload_position)
        self._model = {"plant": plant, "payload_mass": payload_mass, "payload_position": payload_position}
        super().__init__(self.space.defaults if params is None else params, max_voltage, strict)

    def options(self):
        return {"variant": self.variant, "phi": self.phi, **self._model}

    def _surfaces(self, obs: np.ndarray) -> tuple[np.ndarray, ...]:
        e_x, e_xd, e_th, e_thd, r_dd = errors(obs)
        lam_x, lam_th = self.column(0), self.column(1)
        return e_x, e_xd, e_th, e_thd, r_dd, lam_x * e_x + e_xd, lam_th * e_th + e_thd

    def sliding_variable(self, obs):
        """``s_x`` (decoupled, printed) or ``S = alpha s_x + s_th`` (aggregated)."""
        arr, single = self._obs(obs)
        *_, s_x, s_th = self._surfaces(arr)
        s = self.column(2) * s_x + s_th if self.variant == "aggregated" else s_x
        return s[0] if single else s

    @property
    def law_name(self) -> str:  # type: ignore[override]
        return f"smc_{self.variant}"

    def law_params(self):
        return smc_law_params(self.theta, self.phi, self.nominal)

    def describe(self):
        return {**super().describe(), "variant": self.variant, "phi": self.phi}


def smc_law_params(theta: np.ndarray, phi: float, nominal: Any = None) -> np.ndarray:
    """The law's rows: the four parameters, ``phi``, then the nominal plant's constants (Table I's
    unless given)."""
    rows = theta.shape[0]
    c = nominal_plant() if nominal is None else nominal
    return np.column_stack([theta, np.full(rows, phi), np.tile(np.array([float(v) for v in c]), (rows, 1))])


for _variant in VARIANTS:
    register_family(
        Family(
            "smc" if _variant == "decoupled" else f"smc:{_variant}",
            "smc",
            f"smc-{_variant}",
            f"SMC {_variant}",
            SMC_SPACES[_variant],
            builder(SMC, variant=_variant),
            law_name=f"smc_{_variant}",
            law_params=smc_law_params,
            variant=_variant,
            default=_variant == "decoupled",
        )
    )


def aggregated_alpha_limit(params: PlantParams | None = None) -> float:
    """``alpha`` at which ``alpha b_x + b_th`` vanishes at upright (2.8155 rad/m for Table I)."""
    c = nominal_plant(params)
    _, _, b_x, b_th = affine_split(np.zeros(1), np.zeros(1), np.zeros(1), c)
    return float(-b_th[0] / b_x[0])


def aggregated_sliding_poles(lambda_x: float, lambda_th: float, alpha: float, params: PlantParams | None = None) -> np.ndarray:
    """Poles of the linearised reduced (sliding) dynamics on ``S = 0`` of the aggregated law.

    On the surface the equivalent control makes ``S_dot = 0``; with the state
    ``(x, x_dot, theta)`` and ``theta_dot`` eliminated by ``S = 0`` this is a linear 3rd-order
    system whose poles are returned (computed from the linearisation, x_ref = 0)."""
    a, b = linearize(params or PlantParams())
    # S = alpha (lambda_x e_x + e_x_dot) + lambda_th e_th + e_th_dot with e = -state (x_ref = 0)
    c = -np.array([alpha * lambda_x, alpha, lambda_th, 1.0])
    # equivalent control: c (A s + B u) = 0 -> u = -(c A s)/(c B); closed loop on the surface
    acl = a - np.outer(b, c @ a) / (c @ b)
    # restrict to S = 0: coordinates (x, x_dot, theta); theta_dot = -(c0 x + c1 x_dot + c2 theta)/c3
    t = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-c[0] / c[3], -c[1] / c[3], -c[2] / c[3]]])
    reduced = np.linalg.pinv(t) @ acl @ t
    return np.linalg.eigvals(reduced)
