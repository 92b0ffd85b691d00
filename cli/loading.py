"""Turning ``--controller/--variant/--params`` into a policy (presets, tune results, PPO models)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cli.common import fail
from controllers.base import Policy
from controllers.presets import get_preset, preset_names
from controllers.spec import CONTROLLERS, ControllerSpec
from tuners.runtime.files import read_json

ALL_CONTROLLERS = (*CONTROLLERS, "ppo")


def load_params_file(path: Path) -> dict[str, Any]:
    try:
        data = read_json(path, "parameter file")
    except ValueError as exc:
        fail(f"--params: {exc}")
    if not isinstance(data, dict) or not ("best_params" in data or "params" in data):
        fail(f"--params: {path} has no 'best_params' (a twsbr tune result.json) or 'params' key")
    return data


def build_policy(controller: str, variant: str | None, params: str | None, max_voltage: float,
                 switching: bool = True) -> tuple[Any, ControllerSpec | None, dict[str, Any]]:
    """The policy, its spec (None for PPO) and a description of where its parameters came from.
    ``controller`` may carry its option (``smc:aggregated``, ``sfsmc:nosw``)."""
    if ":" in controller:
        parsed = ControllerSpec.parse(controller)
        if variant is not None and parsed.variant != variant:
            fail(f"--variant: {controller} already names its variant")
        controller, variant, switching = parsed.controller, parsed.variant, parsed.switching
    if controller not in ALL_CONTROLLERS:
        fail(f"--controller: unknown value {controller!r}; allowed: {', '.join(ALL_CONTROLLERS)}")
    if controller == "ppo":
        from controllers.ppo import load_ppo_policy

        if params is None:
            fail("--params: --controller ppo needs a model.zip from `twsbr train-ppo`")
        try:
            return load_ppo_policy(params, max_voltage=max_voltage), None, {"source": str(params)}
        except (ValueError, ImportError) as exc:
            fail(f"--params: {exc}")
    ControllerSpec(controller, variant, switching)  # refuses a bad --variant before any file is read
    phi: Any = 1.0
    values: Any = None
    if params is None:
        source = {"source": "default preset"}  # the parameter space's defaults (of the SMC's variant)
    elif Path(params).suffix == ".json" or Path(params).exists():
        data = load_params_file(Path(params))
        saved = data.get("controller")
        if saved is not None and saved != controller:
            fail(f"--params: {params} holds a {saved} controller, not {controller}")
        if controller == "smc":
            saved_variant = data.get("variant")
            if variant is not None and saved_variant is not None and saved_variant != variant:
                fail(f"--variant: {params} holds the {saved_variant} variant, not {variant}")
            variant = variant or saved_variant
        if controller == "sfsmc" and data.get("switching") is False:
            switching = False
        values = data.get("best_params", data.get("params"))
        phi = (data.get("settings") or {}).get("phi", data.get("phi", phi))
        source = {"source": str(params)}
    else:
        names = preset_names(controller)
        if params not in names:
            fail(f"--params: {params!r} is neither a file nor a preset of {controller}; presets: {', '.join(names)}")
        preset = get_preset(controller, params)
        if controller == "smc":
            if variant is not None and variant != preset["variant"]:
                fail(f"--params: preset {params} is for the {preset['variant']} variant, not {variant}")
            variant = preset["variant"]
        values = preset["params"]
        source = {"source": f"preset {params}"}
    spec = ControllerSpec(controller, variant, switching, phi if controller != "lqr" else 1.0)
    try:
        if isinstance(values, dict):
            values = spec.space.from_dict(values)
        policy: Policy = spec.build(values, max_voltage=max_voltage)
    except ValueError as exc:
        fail(f"--params: {exc}")
    return policy, spec, source
