"""Fixed policies for the TWSBR: LQR, SFSMC and SMC (and a PPO adapter in ``controllers.ppo``).

Observations ``(n, 7)`` in, normalised voltages ``(n, 1)`` out; no env inside. Depends on
``twsbr_gym`` only for the nominal plant's formulas."""

from __future__ import annotations

from typing import Any

from controllers.base import ParameterSpace, Policy
from controllers.lqr import LQR, lqr_gain
from controllers.presets import PRESETS, get_preset, preset_names
from controllers.sfsmc import SFSMC
from controllers.smc import SMC, VARIANTS

__all__ = ["Policy", "ParameterSpace", "LQR", "SFSMC", "SMC", "VARIANTS", "lqr_gain", "PRESETS",
           "get_preset", "preset_names", "make_controller", "CONTROLLERS", "parameter_space"]

CONTROLLERS = ("lqr", "sfsmc", "smc")


def parameter_space(controller: str, variant: str | None = None, switching: bool = True) -> ParameterSpace:
    if controller == "lqr":
        return LQR.space
    if controller == "sfsmc":
        return SFSMC(switching=switching).space
    if controller == "smc":
        from controllers.smc import SMC_SPACES

        v = variant or "decoupled"
        if v not in SMC_SPACES:
            raise ValueError(f"unknown SMC variant {v!r}; allowed: {list(VARIANTS)}")
        return SMC_SPACES[v]
    raise ValueError(f"unknown controller {controller!r}; allowed: {list(CONTROLLERS)}")


def make_controller(controller: str, params: Any = None, *, variant: str | None = None,
                    max_voltage: float = 24.0, strict: bool = True, **kwargs: Any) -> Policy:
    """``make_controller("smc", X, variant="aggregated")``: params ``(d,)`` or ``(n, d)``, a
    preset name, or None for the default preset."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; allowed: {list(CONTROLLERS)}")
    if isinstance(params, str):
        preset = get_preset(controller, params)
        params = preset["params"]
        if controller == "smc":
            if variant is not None and variant != preset["variant"]:
                raise ValueError(f"preset is for the {preset['variant']} variant, not {variant!r}")
            variant = preset["variant"]
    if controller == "lqr":
        return LQR(params, max_voltage=max_voltage, strict=strict, **kwargs)
    if controller == "sfsmc":
        return SFSMC(params, max_voltage=max_voltage, strict=strict, **kwargs)
    return SMC(params, max_voltage=max_voltage, strict=strict, variant=variant or "decoupled", **kwargs)

