"""The controller families: one registry, one entry per member, everything about a member with it.

A `Family` is what ``--controller`` names (``lqr``, ``sfsmc``, ``sfsmc:nosw``, ``smc``, ``smc:printed``,
``smc:aggregated``): its parameter space, how it builds a batched policy from a ``(candidates, d)`` array, the
pure law the fused episode loop runs and that law's parameters computed straight from the array, its presets,
its label and file key. The built-in families register themselves in their own modules (``lqr.py``,
``sfsmc.py``, ``smc.py``);
[`twsbr_gym.controllers.spec.ControllerSpec`][twsbr_gym.controllers.spec.ControllerSpec], ``twsbr
tune/simulate/evaluate`` and the docs read this registry and nothing else.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from twsbr_gym.controllers.base import ParameterSpace, Policy
from twsbr_gym.controllers.presets import PRESETS
from twsbr_gym.params import MAX_VOLTAGE

__all__ = ["Family", "FAMILIES", "register_family", "controller_kinds", "members", "family_named"]


@dataclass(frozen=True)
class Family:
    """One registered controller family.

    Args:
        name: what ``--controller`` takes (``smc:aggregated``); ``controller`` the kind a result
            file records (``smc``), with ``variant`` and ``switching`` naming the member.
        key, label: the member in file names and tables (``smc-aggregated``, ``SMC aggregated``).
        space: names, units, bounds and defaults of the tunable parameters.
        build: ``build(params, max_voltage=..., strict=..., phi=...) -> Policy`` (params ``(d,)``,
            ``(n, d)`` or None for the defaults).
        law_name, law_params: the pure law of [`twsbr_gym.controllers.laws`][twsbr_gym.controllers.laws] and its parameter rows
            ``law_params(theta (n, d), phi) -> (n, d')``, for the fused episode loop (None: the
            family runs on the step-by-step path only).
        takes_phi: whether the boundary layer ``phi`` is a structural option of the family.
        default: the member a bare ``controller`` name means (``smc`` is ``smc:decoupled``).
        law: instead of ``law_name``, a user's own pure law (the same signature, numba-compilable):
            compiled here for the fused loop ([`twsbr_gym.controllers.user`][twsbr_gym.controllers.user]).
        source: where a user's law came from (its file and sha256); None for the built-ins.
    """

    name: str
    controller: str
    key: str
    label: str
    space: ParameterSpace
    build: Callable[..., Policy]
    law_name: str | None = None
    law_params: Callable[[np.ndarray, float], np.ndarray] | None = None
    variant: str | None = None
    switching: bool = True
    takes_phi: bool = True
    default: bool = True
    law: Callable[..., float] | None = None
    source: Any = None

    @property
    def compiled(self) -> bool:
        """Whether the fused episode loop can run this member."""
        return self.law_params is not None and (self.law_name is not None or self.law is not None)

    def compiled_law(self) -> Any:
        """The member's law compiled by numba, as the fused episode loop calls it."""
        if self.law_name is not None:
            from twsbr_gym.controllers.laws import compiled_laws

            return getattr(compiled_laws(), self.law_name)
        return _compiled_user_law(self.law)

    @property
    def presets(self) -> list[str]:
        """The presets of [`twsbr_gym.controllers.presets.PRESETS`][twsbr_gym.controllers.presets.PRESETS]
        that belong to this member (a preset
        that names no variant belongs to every variant of its kind)."""
        return [n for (c, n), p in PRESETS.items() if c == self.controller and p.get("variant", self.variant) == self.variant]

    def preset(self, name: str) -> tuple[float, ...]:
        if name not in self.presets:
            raise ValueError(f"unknown preset {name!r} for {self.name}; allowed: {self.presets}")
        return tuple(float(v) for v in PRESETS[(self.controller, name)]["params"])


FAMILIES: dict[str, Family] = {}
"""The registered families by ``name``."""


def builder(make: Callable[..., Any], *, takes_phi: bool = True, **options: Any) -> Callable[..., Any]:
    """A family's ``build(params=None, max_voltage=MAX_VOLTAGE, strict=True, phi=1.0)`` for a
    policy class (or any callable) taking ``(params, max_voltage=, strict=)``, ``phi=`` where
    ``takes_phi``, and the member's fixed ``options`` (``variant=``, ``switching=``, ...)."""

    def build(params: Any = None, max_voltage: float = MAX_VOLTAGE, strict: bool = True, phi: float = 1.0) -> Any:
        return make(params, max_voltage=max_voltage, strict=strict, **({"phi": phi} if takes_phi else {}), **options)

    return build


def register_family(family: Family) -> Family:
    """Register a family under its ``name`` (a second one of that name is refused)."""
    if not isinstance(family, Family):
        raise ValueError(f"register_family takes a Family, got {family!r}")
    if family.name in FAMILIES and FAMILIES[family.name] != family:
        raise ValueError(f"controller family {family.name!r} is already registered")
    FAMILIES[family.name] = family
    return family


def controller_kinds() -> tuple[str, ...]:
    """The registered kinds (``lqr``, ``sfsmc``, ``smc``, ...), in registration order."""
    return tuple(dict.fromkeys(f.controller for f in FAMILIES.values()))


def members(controller: str) -> list[Family]:
    """The registered members of one kind."""
    return [f for f in FAMILIES.values() if f.controller == controller]


def family_named(name: str) -> Family | None:
    return FAMILIES.get(name)


@functools.cache
def _compiled_user_law(law: Callable[..., float]) -> Any:  # pragma: no mutate block
    from twsbr_gym import jit

    return jit.njit(error_model="numpy", boundscheck=True)(law)
