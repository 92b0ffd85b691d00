"""Fixed policies for the TWSBR: LQR, SFSMC and SMC (and a PPO adapter in ``twsbr_gym.controllers.ppo``).

Observations ``(n, 7)`` in, normalised voltages ``(n, 1)`` out; no env inside. A
`ControllerSpec` names a family and builds its (batched) controllers; depends on
``twsbr_gym`` only for the nominal plant's formulas and the rollout protocol."""

from __future__ import annotations

from typing import Any

from twsbr_gym.controllers.base import ParameterSpace, Policy
from twsbr_gym.controllers.compose import Stacked
from twsbr_gym.controllers.lqr import LQR, lqr_gain
from twsbr_gym.controllers.presets import PRESETS, get_preset, preset_names
from twsbr_gym.controllers.registry import FAMILIES, Family, register_family
from twsbr_gym.controllers.sfsmc import SFSMC
from twsbr_gym.controllers.smc import SMC, VARIANTS
from twsbr_gym.controllers.spec import CONTROLLERS, ControllerSpec
from twsbr_gym.params import MAX_VOLTAGE

__all__ = [
    "Policy",
    "ParameterSpace",
    "LQR",
    "SFSMC",
    "SMC",
    "VARIANTS",
    "lqr_gain",
    "PRESETS",
    "Stacked",
    "get_preset",
    "preset_names",
    "make_controller",
    "CONTROLLERS",
    "ControllerSpec",
    "FAMILIES",
    "Family",
    "register_family",
]


def make_controller(
    controller: str,
    params: Any = None,
    *,
    variant: str | None = None,
    switching: bool = True,
    phi: float = 1.0,
    max_voltage: float = MAX_VOLTAGE,
    strict: bool = True,
) -> Policy:
    """``make_controller("smc", X, variant="aggregated")``: params ``(d,)`` or ``(n, d)``, a
    preset name (an SMC preset brings its variant), or None for the member's defaults."""
    if isinstance(params, str):
        spec, params = ControllerSpec.with_preset(controller, params, variant, switching, phi)
    else:
        spec = ControllerSpec(controller, variant, switching, phi)
    return spec.build(params, max_voltage=max_voltage, strict=strict)
