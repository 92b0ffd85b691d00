"""The model as CasADi expressions: the one text of [`twsbr_gym.dynamics.make_dynamics`][twsbr_gym.dynamics.make_dynamics].

`symbolic_model` closes [`make_dynamics`][twsbr_gym.dynamics.make_dynamics] over CasADi's ``sin`` and
``cos`` and derives the plant's constants with [`twsbr_gym.params.mass_terms`][twsbr_gym.params.mass_terms] (the formulas
[`derive`][twsbr_gym.params.derive] uses), so the symbolic model is the simulated one, not a copy:

``f(s, va, force, force_moment, p) -> s_dot``, with ``s = (x, x_dot, theta, theta_dot)`` [m, m/s,
rad, rad/s], ``va`` [V], the external ``force`` [N] and its moment ``force_moment`` [N m] about the
axle (as the env applies them), and ``p`` the ten [`PlantParams`][twsbr_gym.params.PlantParams] in
[`names`][twsbr_gym.params.PlantParams.names] order followed by the payload mass [kg] and position
(fraction of ``com_height``). Its Jacobians at upright rest are [`linearize`][twsbr_gym.dynamics.linearize]'s
``A`` and ``B`` (tested to 1e-9); `symbolic_linearization` gives them as a CasADi function.

CasADi is an optional extra (``pip install -e '.[symbolic]'``); without it, one line says so.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from twsbr_gym.dynamics import make_dynamics
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.params import PlantConstants, PlantParams, mass_terms

__all__ = ["symbolic_model", "symbolic_linearization", "parameter_vector", "SYMBOLIC_EXTRA_HINT"]

SYMBOLIC_EXTRA_HINT = "the symbolic model needs CasADi: pip install -c constraints.txt -e '.[symbolic]'"


def _casadi() -> Any:
    try:
        import casadi
    except ImportError:
        raise InvalidArgument("symbolic", SYMBOLIC_EXTRA_HINT) from None
    return casadi


def parameter_vector(params: PlantParams | None = None, payload_mass: float = 0.0, payload_position: float = 1.0) -> np.ndarray:
    """``p`` of `symbolic_model` for these parameters and payload."""
    params = params or PlantParams()
    return np.array([float(getattr(params, n)) for n in PlantParams.names()] + [payload_mass, payload_position])


def symbolic_model(simplified_motor: bool = False) -> Any:
    """``casadi.Function('twsbr', [s, va, force, force_moment, p], [s_dot])`` (SX)."""
    ca = _casadi()
    s = ca.SX.sym("s", 4)
    va, force, moment = ca.SX.sym("va"), ca.SX.sym("force"), ca.SX.sym("force_moment")
    names = PlantParams.names()
    p = ca.SX.sym("p", len(names) + 2)
    fields = SimpleNamespace(**{n: p[i] for i, n in enumerate(names)})
    beta, ml, j, a = mass_terms(fields, p[len(names)], p[len(names) + 1])
    c = PlantConstants(
        beta, ml, j, a, fields.back_emf_constant, fields.wheel_radius, fields.gravity, 0.0 if simplified_motor else 1.0
    )
    x_ddot, theta_ddot = make_dynamics(ca.sin, ca.cos).accel(s[1], s[2], s[3], va, force, moment, c)
    s_dot = ca.vertcat(s[1], x_ddot, s[3], theta_ddot)
    return ca.Function("twsbr", [s, va, force, moment, p], [s_dot], ["s", "va", "force", "force_moment", "p"], ["s_dot"])


def symbolic_linearization(simplified_motor: bool = False) -> Any:
    """``casadi.Function('twsbr_ab', [s, va, p], [A, B])``: the Jacobians of `symbolic_model`
    (no external force) at any state and voltage."""
    ca = _casadi()
    f = symbolic_model(simplified_motor)
    s, va, p = ca.SX.sym("s", 4), ca.SX.sym("va"), ca.SX.sym("p", f.size1_in(4))
    s_dot = f(s, va, 0.0, 0.0, p)
    return ca.Function("twsbr_ab", [s, va, p], [ca.jacobian(s_dot, s), ca.jacobian(s_dot, va)], ["s", "va", "p"], ["A", "B"])
