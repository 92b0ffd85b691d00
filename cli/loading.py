"""Turning ``--controller/--variant/--params`` into a policy (presets, tune results, files)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from cli.common import fail
from controllers import CONTROLLERS, make_controller, parameter_space, preset_names
from controllers.base import Policy
from controllers.smc import VARIANTS

ALL_CONTROLLERS = (*CONTROLLERS, "ppo")


def load_params_file(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        fail(f"--params: cannot read {path} ({exc.strerror})")
    except json.JSONDecodeError as exc:
        fail(f"--params: {path} is not valid JSON ({exc.msg} at line {exc.lineno})")
    if not isinstance(data, dict) or not ("best_params" in data or "params" in data):
        fail(f"--params: {path} has no 'best_params' (a twsbr tune result.json) or 'params' key")
    return data


def build_policy(controller: str, variant: str | None, params: str | None, max_voltage: float,
                 switching: bool = True) -> tuple[Policy, dict[str, Any]]:
    """The policy and a description of where its parameters came from."""
    if controller not in ALL_CONTROLLERS:
        fail(f"--controller: unknown value {controller!r}; allowed: {', '.join(ALL_CONTROLLERS)}")
    if controller == "ppo":
        from controllers.ppo import load_ppo_policy

        if params is None:
            fail("--params: --controller ppo needs a model.zip from `twsbr train-ppo`")
        try:
            return load_ppo_policy(params, max_voltage=max_voltage), {"source": str(params)}
        except (ValueError, ImportError) as exc:
            fail(f"--params: {exc}")
    if variant is not None and controller != "smc":
        fail(f"--variant: only the smc controller has variants ({', '.join(VARIANTS)})")
    if variant is not None and variant not in VARIANTS:
        fail(f"--variant: unknown value {variant!r}; allowed: {', '.join(VARIANTS)}")
    source: dict[str, Any] = {}
    values: Any = None
    kwargs: dict[str, Any] = {}
    if params is None:
        source["source"] = "default preset"  # the parameter space's defaults (of the SMC's variant)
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
        p = data.get("best_params", data.get("params"))
        try:
            space = parameter_space(controller, variant, switching)
            values = space.from_dict(p) if isinstance(p, dict) else p
        except ValueError as exc:
            fail(f"--params: {exc}")
        source["source"] = str(params)
    else:
        names = preset_names(controller)
        if params not in names:
            fail(f"--params: {params!r} is neither a file nor a preset of {controller}; presets: {', '.join(names)}")
        values = params
        source["source"] = f"preset {params}"
    if controller == "sfsmc" and not switching:
        kwargs["switching"] = False
    try:
        policy = make_controller(controller, values, variant=variant, max_voltage=max_voltage, **kwargs)
    except ValueError as exc:
        fail(f"--params: {exc}")
    return policy, source
