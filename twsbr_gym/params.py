"""Plant parameters of the two-wheeled self-balancing robot and the constants derived from them.

Units are SI throughout: kg, m, s, V, A, N, rad. The values are Table I of Karam, Habeeb and
Mjeed; see docs/model.md for what each one means here (``wheel_mass`` and
``wheel_inertia`` are *per wheel*; ``body_inertia`` is about the body's own centre of mass).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "PlantParams",
    "PlantConstants",
    "PayloadGeometry",
    "derive",
    "payload_geometry",
    "PARAMETER_UNITS",
    "DEFAULT_DT",
    "MAX_VOLTAGE",
]

DEFAULT_DT = 0.01
"""The control period [s]: one action held for this long (zero-order hold)."""
MAX_VOLTAGE = 24.0
"""The amplifier limit [V] of the robot's amplifier: ``|Va| <= MAX_VOLTAGE`` unless an env or a run is given
another (the one home of the 24 V every default and the suite's judgement read)."""


PARAMETER_UNITS: dict[str, str] = {
    "body_mass": "kg",
    "wheel_mass": "kg",
    "wheel_inertia": "kg m^2",
    "body_inertia": "kg m^2",
    "com_height": "m",
    "wheel_radius": "m",
    "torque_constant": "N m/A",
    "back_emf_constant": "V s/rad",
    "resistance": "ohm",
    "gravity": "m/s^2",
}

# Parameters that must be strictly positive; the motor constants may be zero (a passive robot).
_STRICTLY_POSITIVE = ("body_mass", "body_inertia", "com_height", "wheel_radius", "resistance")


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters (paper, Table I).

    Args:
        body_mass: body mass ``Mp`` [kg].
        wheel_mass: mass of **each** of the two wheels ``Mw`` [kg].
        wheel_inertia: inertia of **each** wheel about its axle ``Iw`` [kg m^2].
        body_inertia: body inertia about its own centre of mass ``Ip`` [kg m^2].
        com_height: axle to body centre of mass ``l`` [m].
        wheel_radius: ``r`` [m].
        torque_constant: ``Km`` per motor [N m/A].
        back_emf_constant: ``Ke`` [V s/rad].
        resistance: armature resistance ``R`` [ohm].
        gravity: ``g`` [m/s^2].
    """

    body_mass: float = 6.0
    wheel_mass: float = 0.3
    wheel_inertia: float = 1.7e-3
    body_inertia: float = 0.29
    com_height: float = 0.2
    wheel_radius: float = 0.077
    torque_constant: float = 45.8e-3
    back_emf_constant: float = 45.8e-3
    resistance: float = 2.49
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            arr = np.asarray(value, dtype=float)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{f.name} must be finite, got {value!r}")
            if f.name in _STRICTLY_POSITIVE:
                if np.any(arr <= 0):
                    raise ValueError(f"{f.name} must be > 0 [{PARAMETER_UNITS[f.name]}], got {value!r}")
            elif np.any(arr < 0):
                raise ValueError(f"{f.name} must be >= 0 [{PARAMETER_UNITS[f.name]}], got {value!r}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The parameter names, in Table I order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> PlantParams:
        """Build from keyword arguments, rejecting unknown names with the list of valid ones."""
        unknown = sorted(set(kwargs) - set(cls.names()))
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {unknown}; allowed: {list(cls.names())}")
        return cls(**kwargs)

    def replace(self, **changes: Any) -> PlantParams:
        """A copy with some parameters changed (validated)."""
        return dataclasses.replace(self, **changes)

    def scaled(self, factors: dict[str, Any]) -> PlantParams:
        """A copy with each named parameter multiplied by its factor (parameter mismatch)."""
        unknown = sorted(set(factors) - set(self.names()))
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {unknown}; allowed: {list(self.names())}")
        return self.replace(**{k: getattr(self, k) * v for k, v in factors.items()})

    def to_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in self.names()}


class PlantConstants(NamedTuple):
    """What the equations of motion need, derived by `derive` (floats, or arrays for a batch).

    beta [kg] translating mass; mL [kg m] first moment of the body about the axle; J [kg m^2] body
    inertia about the axle; a [N m/V] stall torque per volt of both motors; Ke [V s/rad];
    r [m]; g [m/s^2]; coupling 1 for the full motor model (back-EMF on the motor's speed relative
    to the body), 0 for the simplified one (back-EMF on the wheel speed only).
    """

    beta: Any
    mL: Any
    J: Any
    a: Any
    Ke: Any
    r: Any
    g: Any
    coupling: Any


class PayloadGeometry(NamedTuple):
    """Where the body's mass sits once a payload is added: ``Q`` [m] payload distance from the axle,
    ``Lg`` [m] axle to the combined centre of mass, ``Ig`` [kg m^2] inertia about that centre."""

    Q: Any
    Lg: Any
    Ig: Any


def _check_payload(payload_mass: Any, payload_position: Any) -> None:
    m = np.asarray(payload_mass, dtype=float)
    y = np.asarray(payload_position, dtype=float)
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(y))):
        raise ValueError(f"payload_mass and payload_position must be finite, got {payload_mass!r}, {payload_position!r}")
    if np.any(m < 0):
        raise ValueError(f"payload_mass must be >= 0 kg, got {payload_mass!r}")


def payload_geometry(params: PlantParams, payload_mass: Any = 0.0, payload_position: Any = 1.0) -> PayloadGeometry:
    """``Q = y l``, ``Lg = (Mp l + M Q)/(Mp + M)`` and ``Ig = Ip + Mp (l - Lg)^2 + M (Q - Lg)^2``."""
    _check_payload(payload_mass, payload_position)
    l, mp, m = params.com_height, params.body_mass, payload_mass
    q = payload_position * l
    lg = (mp * l + m * q) / (mp + m)
    ig = params.body_inertia + mp * (l - lg) ** 2 + m * (q - lg) ** 2
    return PayloadGeometry(q, lg, ig)


def mass_terms(p: Any, m: Any, payload_position: Any) -> tuple[Any, Any, Any, Any]:
    """``(beta, mL, J, a)`` of parameters ``p`` (anything with `PlantParams`'s fields:
    floats, arrays or symbols) and a payload ``m`` [kg] at ``payload_position * com_height``; the
    formulas `derive` and the symbolic model ([`twsbr_gym.symbolic`][twsbr_gym.symbolic]) share."""
    q = payload_position * p.com_height
    beta = 2.0 * p.wheel_mass + 2.0 * p.wheel_inertia / p.wheel_radius**2 + p.body_mass + m
    ml = p.body_mass * p.com_height + m * q
    j = p.body_inertia + p.body_mass * p.com_height**2 + m * q**2
    return beta, ml, j, 2.0 * p.torque_constant / p.resistance


def derive(
    params: PlantParams, payload_mass: Any = 0.0, payload_position: Any = 1.0, simplified_motor: bool = False
) -> PlantConstants:
    """Derive the constants of the equations of motion (the one place that does it).

    ``payload_mass`` [kg] is a point mass at ``payload_position * com_height`` along the body axis.
    Works on floats and, element-wise, on arrays of per-sub-env parameters.
    """
    _check_payload(payload_mass, payload_position)
    coupling = 0.0 if simplified_motor else 1.0
    beta, ml, j, a = mass_terms(params, payload_mass, payload_position)
    p, r = params, params.wheel_radius
    if isinstance(beta, float):
        return PlantConstants(beta, ml, j, a, float(p.back_emf_constant), float(r), float(p.gravity), coupling)
    shape = np.broadcast(beta, ml, j, a, r).shape
    return PlantConstants(
        *(
            np.broadcast_to(np.asarray(v, dtype=float), shape).copy()
            for v in (beta, ml, j, a, p.back_emf_constant, r, p.gravity, coupling)
        )
    )
