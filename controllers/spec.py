"""``ControllerSpec``: the identity of a controller family, the one value every caller passes.

A spec names the family (``lqr``, ``sfsmc``, ``smc``), the SMC's variant, whether the SFSMC keeps
its switching term and the boundary layer ``phi``. It knows its parameter space, builds the
(batched) controller for a parameter array, and has one key and one text form:

====================  ==================  ==================
spec                  ``name`` (parsed)   ``key`` (files)
====================  ==================  ==================
LQR                   ``lqr``             ``lqr``
SFSMC                 ``sfsmc``           ``sfsmc-sw``
SFSMC, ``k_x = 0``    ``sfsmc:nosw``      ``sfsmc-nosw``
SMC decoupled         ``smc``             ``smc-decoupled``
SMC aggregated        ``smc:aggregated``  ``smc-aggregated``
====================  ==================  ==================

``ControllerSpec.parse(spec.name) == spec`` for every spec with the default ``phi``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from controllers.base import ParameterSpace, Policy
from controllers.lqr import LQR
from controllers.presets import get_preset, preset_names
from controllers.sfsmc import SFSMC, SFSMC_SPACE, STATE_FEEDBACK_SPACE
from controllers.smc import SMC, SMC_SPACES, VARIANTS
from twsbr_gym.errors import InvalidArgument

__all__ = ["ControllerSpec", "CONTROLLERS", "DEFAULT_VARIANT"]

CONTROLLERS = ("lqr", "sfsmc", "smc")
DEFAULT_VARIANT = "decoupled"
_LABELS = {"lqr": "LQR", "sfsmc": "SFSMC", "smc": "SMC"}


@dataclass(frozen=True)
class ControllerSpec:
    """A controller family and its structural options (not its tuned parameters).

    Args:
        controller: ``lqr``, ``sfsmc`` or ``smc``.
        variant: the SMC's ``decoupled`` (default), ``printed`` or ``aggregated``; None otherwise.
        switching: False gives the SFSMC's pure state-feedback ablation (``k_x = 0``).
        phi: boundary layer of the sliding-mode controllers (1 m/s and rad/s).
    """

    controller: str = "sfsmc"
    variant: str | None = None
    switching: bool = True
    phi: float = 1.0

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise InvalidArgument.unknown("controller", self.controller, CONTROLLERS)
        if self.controller == "smc":
            variant = DEFAULT_VARIANT if self.variant is None else self.variant
            if variant not in VARIANTS:
                raise InvalidArgument.unknown("variant", variant, VARIANTS)
            object.__setattr__(self, "variant", variant)
        elif self.variant is not None:
            raise InvalidArgument("variant", f"only the smc controller has variants ({', '.join(VARIANTS)})")
        if not isinstance(self.switching, bool):
            raise InvalidArgument("switching", f"must be true or false, got {self.switching!r}")
        if not self.switching and self.controller != "sfsmc":
            raise InvalidArgument("switching", "only the sfsmc controller can drop its switching term")
        if isinstance(self.phi, bool) or not isinstance(self.phi, int | float) or not (math.isfinite(self.phi) and self.phi > 0):
            raise InvalidArgument("phi", f"must be > 0, got {self.phi!r}")
        object.__setattr__(self, "phi", float(self.phi))

    # -- text forms ---------------------------------------------------------------------------
    @classmethod
    def parse(cls, text: str, phi: float = 1.0) -> ControllerSpec:
        """``"sfsmc"``, ``"sfsmc:nosw"``, ``"smc"``, ``"smc:aggregated"``, ``"lqr"``."""
        if isinstance(text, ControllerSpec):
            return text
        if not isinstance(text, str):
            raise InvalidArgument("controller", f"expected a name such as 'smc:aggregated', got {text!r}")
        name, sep, option = text.partition(":")
        unknown = InvalidArgument.unknown("controller", text, ("lqr", "sfsmc", "sfsmc:nosw", "smc",
                                                               f"smc:<{'|'.join(VARIANTS)}>"))
        if name not in CONTROLLERS or (sep and not option):
            raise unknown
        if name == "sfsmc" and sep:
            if option != "nosw":
                raise unknown
            return cls("sfsmc", switching=False, phi=phi)
        if name == "smc":
            if sep and option not in VARIANTS:
                raise unknown
            return cls("smc", option or None, phi=phi)
        if sep:
            raise unknown
        return cls(name, phi=phi)

    @property
    def name(self) -> str:
        """The short text :meth:`parse` reads (defaults left out)."""
        if self.controller == "smc":
            return "smc" if self.variant == DEFAULT_VARIANT else f"smc:{self.variant}"
        if self.controller == "sfsmc" and not self.switching:
            return "sfsmc:nosw"
        return self.controller

    @property
    def key(self) -> str:
        """The key of files and tables: ``smc-decoupled``, ``sfsmc-sw``, ``sfsmc-nosw``, ``lqr``."""
        if self.controller == "lqr":
            return "lqr"
        return f"{self.controller}-{self.variant or ('sw' if self.switching else 'nosw')}"

    @property
    def label(self) -> str:
        """A human-readable name: ``SMC decoupled``, ``SFSMC``, ``SFSMC k_x=0``."""
        if self.controller == "smc":
            return f"SMC {self.variant}"
        if self.controller == "sfsmc" and not self.switching:
            return "SFSMC k_x=0"
        return _LABELS[self.controller]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ControllerSpec:
        if not isinstance(data, dict):
            raise InvalidArgument("controller", f"expected a table with keys controller, variant, switching, phi; got {data!r}")
        unknown = sorted(set(data) - {"controller", "variant", "switching", "phi"})
        if unknown:
            raise InvalidArgument("controller", f"unknown key(s) {unknown}; allowed: controller, variant, switching, phi")
        return cls(**data)

    # -- what a spec does ---------------------------------------------------------------------------
    @property
    def space(self) -> ParameterSpace:
        """Names, units, bounds and defaults of the tunable parameters."""
        if self.controller == "lqr":
            return LQR.space
        if self.controller == "sfsmc":
            return SFSMC_SPACE if self.switching else STATE_FEEDBACK_SPACE
        return SMC_SPACES[self.variant]

    def preset_names(self) -> list[str]:
        """Presets that fit this spec (an SMC preset belongs to one variant)."""
        return [n for n in preset_names(self.controller)
                if self.controller != "smc" or get_preset("smc", n).get("variant") == self.variant]

    def build(self, params: Any = None, max_voltage: float = 24.0, strict: bool = True) -> Policy:
        """The (batched) controller with parameters ``(d,)`` or ``(n, d)`` (None: the defaults)."""
        if self.controller == "lqr":
            return LQR(params, max_voltage=max_voltage, strict=strict)
        if self.controller == "sfsmc":
            return SFSMC(params, max_voltage=max_voltage, strict=strict, phi=self.phi, switching=self.switching)
        return SMC(params, max_voltage=max_voltage, strict=strict, variant=self.variant, phi=self.phi)
