"""``ControllerSpec``: the identity of a controller family, the one value every caller passes.

A spec names the family (``lqr``, ``sfsmc``, ``smc``), the SMC's variant, whether the SFSMC keeps
its switching term and the boundary layer ``phi``. It knows its parameter space, builds the
(batched) controller for a parameter array, and has one key and one text form:

| spec | ``name`` (parsed) | ``key`` (files) |
|---|---|---|
| LQR | ``lqr`` | ``lqr`` |
| SFSMC | ``sfsmc`` | ``sfsmc-sw`` |
| SFSMC, ``k_x = 0`` | ``sfsmc:nosw`` | ``sfsmc-nosw`` |
| SMC decoupled | ``smc`` | ``smc-decoupled`` |
| SMC aggregated | ``smc:aggregated`` | ``smc-aggregated`` |

``ControllerSpec.parse(spec.name) == spec`` for every spec with the default ``phi``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from twsbr_gym.controllers import lqr, memory, mpc, sfsmc, smc  # noqa: F401  (the built-in families register themselves)
from twsbr_gym.controllers.base import ParameterSpace, Policy
from twsbr_gym.controllers.registry import FAMILIES, Family, controller_kinds, members
from twsbr_gym.controllers.user import is_reference, register_law
from twsbr_gym.errors import InvalidArgument, is_number
from twsbr_gym.params import MAX_VOLTAGE

__all__ = ["ControllerSpec", "CONTROLLERS", "DEFAULT_VARIANT"]

CONTROLLERS = ("lqr", "sfsmc", "smc", "mpc", "lqr-i", "observer")
"""The built-in kinds ([`controller_kinds`][twsbr_gym.controllers.registry.controller_kinds] lists every
registered one)."""
DEFAULT_VARIANT = "decoupled"


@dataclass(frozen=True)
class ControllerSpec:
    """A controller family and its structural options (not its tuned parameters): the identity of
    one member of [`twsbr_gym.controllers.registry.FAMILIES`][twsbr_gym.controllers.registry.FAMILIES].

    Args:
        controller: the kind (``lqr``, ``sfsmc``, ``smc`` or a registered one).
        variant: the member of a kind with variants (the SMC's ``decoupled`` (default),
            ``printed`` or ``aggregated``); None otherwise.
        switching: False gives the SFSMC's pure state-feedback ablation (``k_x = 0``).
        phi: boundary layer of the sliding-mode controllers (1 m/s and rad/s).
        sha256: a user's law (``controller`` is ``PATH.py:NAME`` or ``package.module:NAME``,
            [`twsbr_gym.controllers.user`][twsbr_gym.controllers.user]): the hash its file must still have
            (None: as it is now; the spec then holds that hash).
    """

    controller: str = "sfsmc"
    variant: str | None = None
    switching: bool = True
    phi: float = 1.0
    sha256: str | None = None

    def __post_init__(self) -> None:
        if is_reference(self.controller):  # a user's law: loaded, hashed and registered here
            family = register_law(self.controller, self.sha256)
            object.__setattr__(self, "controller", family.controller)
            object.__setattr__(self, "sha256", family.source.sha256)
        elif self.sha256 is not None:
            raise InvalidArgument("controller", f"sha256 is for a user's law file, not {self.controller}")
        found = members(self.controller)
        if not found:
            raise InvalidArgument.unknown("controller", self.controller, controller_kinds())
        variants = [f.variant for f in found if f.variant is not None]
        if variants:
            variant = next(f.variant for f in found if f.default) if self.variant is None else self.variant
            if variant not in variants:
                raise InvalidArgument.unknown("variant", variant, tuple(variants))
            object.__setattr__(self, "variant", variant)
        elif self.variant is not None:
            having = [k for k in controller_kinds() if any(f.variant for f in members(k))]
            raise InvalidArgument(
                "variant",
                f"only the {', '.join(having)} controller has variants "
                f"({', '.join(f.variant for k in having for f in members(k))})",
            )
        if not isinstance(self.switching, bool):
            raise InvalidArgument("switching", f"must be true or false, got {self.switching!r}")
        if not any(f.switching == self.switching and f.variant == self.variant for f in found):
            dropping = [k for k in controller_kinds() if any(not f.switching for f in members(k))]
            raise InvalidArgument("switching", f"only the {', '.join(dropping)} controller can drop its switching term")
        if not is_number(self.phi) or not (math.isfinite(self.phi) and self.phi > 0):
            raise InvalidArgument("phi", f"must be > 0, got {self.phi!r}")
        object.__setattr__(self, "phi", float(self.phi))

    @classmethod
    def with_preset(
        cls, controller: str, name: str, variant: str | None = None, switching: bool = True, phi: float = 1.0
    ) -> tuple[ControllerSpec, tuple[float, ...]]:
        """The member of ``controller`` that holds the preset ``name`` (a preset of the SMC names
        its variant) and the preset's parameters; ``ValueError`` naming the presets there are."""
        cls(controller, variant, switching, phi)  # the kind and its options, checked first
        kind = members(controller)
        fits = [f for f in kind if name in f.presets and f.switching == switching]
        if not fits:
            allowed = list(dict.fromkeys(p for f in kind for p in f.presets))
            raise ValueError(f"unknown preset {name!r} for {controller}; allowed: {allowed}")
        holder = next((f for f in fits if f.variant == variant), fits[0])
        if variant is not None and holder.variant != variant:
            raise ValueError(f"preset {name} is for the {holder.variant} variant, not {variant}")
        return cls(controller, holder.variant, switching, phi), holder.preset(name)

    @property
    def family(self) -> Family:
        """This member's registry entry."""
        return next(f for f in members(self.controller) if f.variant == self.variant and f.switching == self.switching)

    # -- text forms ---------------------------------------------------------------------------
    @classmethod
    def parse(cls, text: str, phi: float = 1.0) -> ControllerSpec:
        """A registered family's name (``"sfsmc"``, ``"sfsmc:nosw"``, ``"smc:aggregated"``,
        ``"lqr"``), or ``kind:variant``."""
        if isinstance(text, ControllerSpec):
            return text
        if not isinstance(text, str):
            raise InvalidArgument("controller", f"expected a name such as 'smc:aggregated', got {text!r}")
        if is_reference(text):
            return cls(text, phi=phi)
        kind, _, option = text.partition(":")
        family = FAMILIES.get(text) or next((f for f in members(kind) if option and f.variant == option), None)
        if family is None:
            raise InvalidArgument.unknown("controller", text, tuple(FAMILIES))
        return cls(family.controller, family.variant, family.switching, phi=phi)

    @property
    def name(self) -> str:
        """The short text `parse` reads (defaults left out)."""
        return self.family.name

    @property
    def key(self) -> str:
        """The key of files and tables: ``smc-decoupled``, ``sfsmc-sw``, ``sfsmc-nosw``, ``lqr``."""
        return self.family.key

    @property
    def label(self) -> str:
        """A human-readable name: ``SMC decoupled``, ``SFSMC``, ``SFSMC k_x=0``."""
        return self.family.label

    def to_dict(self) -> dict[str, Any]:
        """``controller, variant, switching, phi`` (and ``sha256`` for a user's law)."""
        data = asdict(self)
        if data["sha256"] is None:
            del data["sha256"]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ControllerSpec:
        if not isinstance(data, dict):
            raise InvalidArgument("controller", f"expected a table with keys controller, variant, switching, phi; got {data!r}")
        unknown = sorted(set(data) - {"controller", "variant", "switching", "phi", "sha256"})
        if unknown:
            raise InvalidArgument("controller", f"unknown key(s) {unknown}; allowed: controller, variant, switching, phi, sha256")
        return cls(**data)

    # -- what a spec does ---------------------------------------------------------------------------
    @property
    def space(self) -> ParameterSpace:
        """Names, units, bounds and defaults of the tunable parameters."""
        return self.family.space

    def preset_names(self) -> list[str]:
        """Presets that fit this spec (an SMC preset belongs to one variant)."""
        return self.family.presets

    def build(self, params: Any = None, max_voltage: float = MAX_VOLTAGE, strict: bool = True) -> Policy:
        """The (batched) controller with parameters ``(d,)`` or ``(n, d)``, or a table of name:
        value (a tune's ``best_params``); None: the defaults."""
        if isinstance(params, Mapping):
            params = self.space.from_dict(dict(params))
        return self.family.build(params, max_voltage=max_voltage, strict=strict, phi=self.phi)

    def law_params(self, x: Any) -> Any:
        """The pure law's parameter rows for candidates ``x`` ``(n, d)`` (not bounds-checked), as
        the built policy's ``law_params()``, without building it; None without a compiled law."""
        f = self.family
        return None if not f.compiled else f.law_params(self.space.validate(x, strict=False), self.phi)
