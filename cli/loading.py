"""Turning ``--controller/--variant/--params`` into a policy (presets, tune results, PPO models)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from twsbr_gym.cli.common import UsageFailure, fail, flag
from twsbr_gym.controllers.base import Policy
from twsbr_gym.controllers.policy_ref import PolicyRef, load_agent
from twsbr_gym.controllers.registry import FAMILIES, controller_kinds, members
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.controllers.user import is_reference, load_policy
from twsbr_gym.errors import InvalidArgument, is_number
from twsbr_gym.inputs import file_sha256
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.tuners.runtime.files import read_json

DEFAULT = "default"
"""``--params default``: a policy's own defaults, whatever it is (a family's ``default`` preset, the
defaults of a user's law's space, nothing for a fixed policy), so policies of every kind can share
one ``evaluate`` with one ``--params`` each."""
AGENTS = ("ppo", "sb3", "residual")
"""``--controller`` values for saved SB3 agents: ``ppo`` (a PPO model.zip), ``sb3`` (PPO, SAC, TD3,
A2C or DDPG, read from the file), ``residual`` (a residual agent's model.zip, with the base it
names; ``sb3`` and ``ppo`` judge one so too)."""
AGENT_HELP = "".join(f" | {a}" for a in AGENTS)
"""``--controller``'s help for the saved agents, after `CONTROLLER_HELP`."""
CONTROLLER_HELP = " | ".join(f for f in FAMILIES if not is_reference(f)) + " | PATH.py:NAME | package.module:NAME"
"""``--controller``'s help: the registered families and a user's own law."""
VARIANT_HELP = "; ".join(
    f"{k} only: " + " | ".join(f.variant for f in members(k)) for k in controller_kinds() if any(f.variant for f in members(k))
)
"""``--variant``'s help: the kinds with variants and theirs, from the registry."""


def load_params_file(path: Path) -> dict[str, Any]:
    try:
        data = read_json(path, "parameter file")
    except ValueError as exc:
        fail(f"--params: {exc}")
    if not isinstance(data, dict) or not ("best_params" in data or "params" in data):
        fail(f"--params: {path} has no 'best_params' (a twsbr tune result.json) or 'params' key")
    values = data.get("best_params", data.get("params"))
    if not isinstance(values, dict | list):
        fail(f"--params: {path}: its parameters must be a table of name: value (or a list), got {values!r}")
    if "switching" in data and not isinstance(data["switching"], bool):
        fail(f"--params: {path}: switching must be true or false, got {data['switching']!r}")
    vector = data.get("best_vector")
    if isinstance(values, dict) and "best_vector" in data and (not isinstance(vector, list) or vector != list(values.values())):
        fail(f"--params: {path}: its best_params and best_vector disagree (a tune writes them equal: the file was edited)")
    return data


def recorded_voltage(params: str | None) -> float | None:
    """The amplifier limit [V] a tune result.json was tuned at (its ``settings.max_voltage``), or
    None for a preset, a model file or a file that records none."""
    if params is None or Path(params).suffix != ".json" or not Path(params).is_file():
        return None
    try:
        data = read_json(Path(params), "parameter file")
    except ValueError:  # whatever is wrong with the file, loading it says so
        return None
    settings = data.get("settings") if isinstance(data, dict) else None
    volts = settings.get("max_voltage") if isinstance(settings, dict) else None
    if volts is None:
        return None
    if not is_number(volts) or not math.isfinite(volts) or volts <= 0:
        fail(f"--params: {params}: settings.max_voltage must be a number > 0 V, got {volts!r}")
    return float(volts)


def _saved_spec(data: dict[str, Any], path: str, asked: ControllerSpec, variant: str | None) -> ControllerSpec:
    """The member a parameter file holds (its controller, variant, switching and phi), checked
    against what was asked for."""
    saved = data.get("controller")
    if saved is not None and saved != asked.controller:
        fail(f"--params: {path} holds a {saved} controller, not {asked.controller}")
    if asked.sha256 is not None:  # a user's law: the file must be as the run recorded it
        try:
            return ControllerSpec(asked.controller, sha256=(data.get("settings") or {}).get("sha256", data.get("sha256")))
        except InvalidArgument as exc:
            fail(f"--params: {path}: {exc.detail}")
    saved_variant = data.get("variant")
    if variant is not None and saved_variant is not None and saved_variant != variant:
        fail(f"--variant: {path} holds the {saved_variant} variant, not {variant}")
    phi = (data.get("settings") or {}).get("phi", data.get("phi", 1.0))
    switching = asked.switching and data.get("switching") is not False
    try:
        return ControllerSpec(
            asked.controller, variant or saved_variant or asked.variant, switching, phi if asked.family.takes_phi else 1.0
        )
    except InvalidArgument as exc:
        fail(f"--params: {path}: {exc.detail}")


def spec_from_flags(
    controller: str, variant: str | None, switching: bool = True, phi: float = 1.0, also: tuple[str, ...] = AGENTS
) -> tuple[ControllerSpec, str | None]:
    """The member ``--controller`` (a registered family's name), ``--variant`` and
    ``--no-switching`` name, and the variant asked for by name (None: the kind's default);
    ``also``: the other values the command takes, for the refusal's list. A user's law
    (``PATH.py:NAME``, ``package.module:NAME``) is loaded and registered as a family."""
    if is_reference(controller):
        if variant is not None:
            fail(f"--variant: not for a user's law ({controller})")
        return ControllerSpec(controller, switching=switching, phi=phi), None
    if controller.partition(":")[0] not in controller_kinds():
        fail(f"--controller: unknown value {controller!r}; allowed: {', '.join([*FAMILIES, *also])}")
    parsed = ControllerSpec.parse(controller)
    if ":" in controller and variant is not None and parsed.variant != variant:
        fail(f"--variant: {controller} already names its variant")
    named = variant if variant is not None else (parsed.variant if ":" in controller else None)
    spec = ControllerSpec(parsed.controller, named, parsed.switching and switching, phi)  # a bad --variant: here
    return spec, named


def build_policy(
    controller: str, variant: str | None, params: str | None, max_voltage: float, switching: bool = True
) -> tuple[Any, ControllerSpec | None, dict[str, Any]]:
    """The policy, its spec (None for an SB3 agent) and a description of where its parameters came
    from. ``controller`` is a registered family's name (``smc:aggregated``, ``sfsmc:nosw``),
    ``ppo`` or ``sb3`` (any SB3 algorithm's ``model.zip``, the algorithm read from the file);
    ``params`` None (the member's defaults), a parameter file or a preset."""
    if controller in AGENTS:
        if params is None:
            fail(f"--params: --controller {controller} needs a model.zip (`twsbr train-ppo`, or any SB3 agent's)")
        try:
            policy = load_agent(params, max_voltage, algorithm="PPO" if controller == "ppo" else None)
        except (ValueError, ImportError) as exc:
            fail(f"--params: {exc}")
        if controller == "residual" and not hasattr(policy, "record"):
            fail(f"--params: {params} is not a residual agent's model.zip (it names no base; `twsbr train-rl --residual`)")
        name = type(policy.model).__name__
        return policy, None, {"source": str(params), "algorithm": name, "label": getattr(policy, "label", name)}
    if is_reference(controller):
        policy, source, tunable = load_policy(controller)
        if not tunable:  # a fixed policy or a factory of one
            if params not in (None, DEFAULT) or variant is not None:
                fail(
                    f"{'--params' if params is not None else '--variant'}: {controller} is a fixed policy "
                    f"(no parameter space); give none, or --params {DEFAULT} beside other policies' --params"
                )
            return policy, None, {"source": controller, "law": source.to_dict(), "label": source.ref.rpartition(":")[2]}
    asked, named = spec_from_flags(controller, variant, switching)
    values: Any = None
    if params is None or (params == DEFAULT and asked.sha256 is not None):  # a user's law: its space's defaults
        spec, source = asked, {"source": "default preset"}  # the parameter space's defaults (of the member)
    elif Path(params).suffix == ".json" or Path(params).exists() or asked.sha256 is not None:
        data = load_params_file(Path(params))
        spec = _saved_spec(data, params, asked, named)
        values, source = data.get("best_params", data.get("params")), {"source": str(params)}
    else:
        try:
            spec, values = ControllerSpec.with_preset(asked.controller, params, named, asked.switching)
        except ValueError as exc:
            if "variant" in str(exc):
                fail(f"--params: {exc}")
            fail(
                f"--params: {params!r} is neither a file nor a preset of {asked.controller}; presets: "
                f"{', '.join(p for f in members(asked.controller) for p in f.presets)}"
            )
        source = {"source": f"preset {params}"}
    try:
        if isinstance(values, dict):
            values = spec.space.from_dict(values)
        policy: Policy = spec.build(values, max_voltage=max_voltage)
    except InvalidArgument as exc:
        fail(f"{flag(exc.argument) if exc.argument == 'solver' else '--params'}: {exc.detail}")
    except ValueError as exc:
        fail(f"--params: {exc}")
    if spec.family.source is not None:
        source["law"] = spec.family.source.to_dict()
    return policy, spec, source


def _name(source: str | None) -> str:
    """What a policy's file is called in its label: a ``model.zip`` or ``result.json`` by its
    folder, any other file by its stem, a preset by its name (never a path)."""
    if not source or not Path(source).exists():
        return source or "default"
    path = Path(source)
    return path.parent.name if path.name in ("model.zip", "result.json") and path.parent.name else path.stem


def _labels(given: list[str], count: int) -> list[str | None]:
    """The ``--label`` of each policy (None: made from its name), one per policy, distinct, not blank."""
    if not given:
        return [None] * count
    if len(given) != count:
        fail(f"--label: give one per policy ({count}), or none; got {len(given)}")
    if any(not label.strip() for label in given) or len(set(given)) != len(given):
        fail("--label: each label must be distinct and not blank")
    return list(given)


def policy_refs(
    controllers: list[str], params: list[str], variant: str | None, given: list[str] = ()
) -> list[tuple[PolicyRef, str]]:
    """The policies ``--controller``/``--params``/``--label`` name, each as a `PolicyRef` a task
    carries to any process, with where it came from; judged at the suite's 24 V."""
    if not controllers:
        fail(f"--controller: give at least one ({', '.join([*FAMILIES, *AGENTS])})")
    if len(controllers) == 1 and len(params) > 1:
        controllers = controllers * len(params)
    if params and len(params) != len(controllers):
        fail(
            f"--params: give one per --controller ({len(controllers)}; `default` for a policy's own defaults "
            f"or a fixed policy), or none, or one --controller; got {len(params)}"
        )
    refs: list[tuple[PolicyRef, str]] = []
    labels: set[str] = set()
    chosen = _labels(list(given), len(controllers))
    for k, name in enumerate(controllers):
        source = params[k] if params else None
        volts = recorded_voltage(source)
        if volts is not None and volts != MAX_VOLTAGE:
            fail(
                f"--params: {source} was tuned at {volts:g} V; the Monte-Carlo suite judges every policy at {MAX_VOLTAGE:g} V "
                f"(simulate it at its own limit: twsbr simulate --params {source})"
            )
        policy, spec, where = build_policy(name, variant, source, MAX_VOLTAGE)
        fixed = "law" in where and spec is None  # a user's policy without parameters: its name alone
        label = chosen[k] or (where["label"] if fixed else f"{spec.label if spec else where['label']} ({_name(source)})")
        if label in labels:
            label = f"{label} #{k + 1}"
        labels.add(label)
        if fixed:  # rebuilt from its file (as hashed now) in any process
            refs.append((PolicyRef(label, law=where["law"]["ref"], sha256=where["law"]["sha256"]), where["source"]))
        elif spec is None:  # the model file's hash: a resume refuses another file in its place
            refs.append((PolicyRef(label, model=str(source), sha256=file_sha256(source, "model file")), where["source"]))
        else:
            refs.append((PolicyRef(label, spec, tuple(float(v) for v in policy.theta[0])), where["source"]))
    return refs


def residual_record(controller: str | None, params: str | None, bound: float | None) -> dict[str, Any] | None:
    """``--residual/--residual-params/--residual-bound`` as a residual agent's record
    (`twsbr_gym.controllers.policy_ref.ResidualRecord`'s table), None without ``--residual``."""
    from twsbr_gym.controllers.policy_ref import ResidualRecord
    from twsbr_gym.controllers.residual import RESIDUAL_BOUND

    if controller is None:
        if params is not None or bound is not None:
            fail(f"{'--residual-params' if params is not None else '--residual-bound'}: only with --residual BASE")
        return None
    if controller in AGENTS:
        fail(f"--residual: the base must be a controller or a user's law, not an SB3 agent ({controller})")
    try:
        ((ref, _),) = policy_refs([controller], [DEFAULT if params is None else params], None)
    except UsageFailure as exc:
        fail(str(exc).replace("--params", "--residual-params").replace("--controller", "--residual"))
    try:
        return ResidualRecord(ref, RESIDUAL_BOUND if bound is None else bound).to_dict()
    except InvalidArgument as exc:
        fail(f"--residual-bound: {exc.detail}")
