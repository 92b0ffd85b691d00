"""rl-zoo3's hyperparameter files for TWSBR-v0, and the project's reading of them.

The project ships one file per algorithm (``hyperparams/ppo.yml``, ``sac.yml``, ``td3.yml`` beside
this module; `hyperparams_file`) in rl-zoo3's format: a mapping from env id to the run's settings.
rl-zoo3 reads them as they are:

    python -m rl_zoo3.train --algo sac --env TWSBR-v0 --gym-packages twsbr_gym \\
        --conf-file "$(twsbr info --zoo sac)"

and ``twsbr train-rl --algo sac --hyperparams FILE`` trains with the same entry in the project's own
loop (held-out evaluation, best model, checkpoints, bit-identical resume). That loop takes a subset
of rl-zoo3's keys, checked here before anything trains (`read_hyperparams`):

- rl-zoo3's own keys ``n_timesteps``, ``n_envs`` and ``env_kwargs`` (``scenario``, ``reference``): the
  defaults of ``--timesteps``, ``--n-envs``, ``--scenario`` and ``--reference`` (an option given wins);
  ``policy`` must be ``MlpPolicy`` and ``normalize`` false (the loop runs without VecNormalize);
  ``noise_type: normal`` with ``noise_std`` is SAC's or TD3's Gaussian action noise; ``policy_kwargs``
  is rl-zoo3's string ``"dict(net_arch=[256, 256], activation_fn=nn.ReLU)"`` (literals and
  ``nn.<activation>`` only: it is parsed, never evaluated) or a mapping of literals;
- every other key must be an argument of the SB3 algorithm's constructor (``learning_rate``,
  ``batch_size``, ...), as numbers or SB3's own strings (SAC's ``ent_coef: auto``); rl-zoo3's
  schedule strings (``lin_3e-4``) and its wrappers and callbacks are refused by name.

A zoo-trained agent is an SB3 ``model.zip`` like any other: ``twsbr evaluate --controller sb3
--params logs/sac/TWSBR-v0_1/TWSBR-v0.zip`` judges it on the suite. rl-zoo3's ``record_video``
has no ``--gym-packages``; ``python -m twsbr_gym.tuners.rl.zoo record_video ARGS`` is that script with
TWSBR-v0 registered.
"""

from __future__ import annotations

import ast
import inspect
import math
import runpy
import sys
from pathlib import Path
from typing import Any

from twsbr_gym.errors import InvalidArgument, is_number
from twsbr_gym.tuners.rl.algorithms import ALGORITHMS

__all__ = ["ENV_ID", "hyperparams_file", "read_hyperparams", "check_entry", "algorithm_kwargs"]
ENV_ID = "TWSBR-v0"
FOLDER = Path(__file__).with_name("hyperparams")
ZOO_KEYS = ("n_timesteps", "n_envs", "env_kwargs", "policy", "normalize", "policy_kwargs", "noise_type", "noise_std")
"""rl-zoo3's keys the project's loop reads itself (the rest go to the SB3 constructor)."""
ZOO_ONLY = (
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "callback",
    "monitor_kwargs",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "normalize_kwargs",
)
"""rl-zoo3's keys that only rl-zoo3 runs (wrappers, callbacks, custom buffers)."""
SET_BY_RUN = ("env", "policy", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model", "action_noise")
"""Constructor arguments the loop sets from its own options."""
ENV_KWARGS = ("scenario", "reference")
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid")
SCHEDULED = ("learning_rate", "clip_range", "clip_range_vf")


def hyperparams_file(algo: str) -> Path:
    """The shipped rl-zoo3 file of ``algo`` (ppo, sac or td3)."""
    if algo not in ALGORITHMS:
        raise InvalidArgument.unknown("algo", algo, ALGORITHMS)
    return FOLDER / f"{algo}.yml"


MAX_EXPANDED_VALUES = 100_000
"""The most values (scalars, lists, mappings) a hyperparameter file may hold once every YAML alias
is expanded: rl-zoo3's own files hold a few hundred."""


def within_size(data: Any, budget: int) -> bool:
    """Whether ``data``, every alias expanded (a shared list counts each time it is reached), holds
    at most ``budget`` values; stops counting as soon as it is over."""
    stack, seen = [data], 0
    while stack:
        value = stack.pop()
        seen += 1
        if seen > budget:
            return False
        if isinstance(value, dict):
            stack.extend(value.keys())
            stack.extend(value.values())
        elif isinstance(value, list | tuple):
            stack.extend(value)
    return True


class _TwiceGiven(ValueError):
    """A YAML mapping that names one key twice."""


def _once_each_loader(yaml: Any) -> Any:
    """PyYAML's ``SafeLoader`` refusing a mapping that gives one key twice (a merge key ``<<``
    may still bring keys the mapping then sets)."""

    class OnceEach(yaml.SafeLoader):
        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            seen: set[str] = set()
            for key, _ in node.value:
                if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                    if key.value in seen:
                        raise _TwiceGiven(repr(key.value))
                    seen.add(key.value)
            return super().construct_mapping(node, deep)

    return OnceEach


def read_hyperparams(path: str | Path, algo: str) -> dict[str, Any]:
    """The ``TWSBR-v0`` entry of an rl-zoo3 file, checked for ``algo`` (`check_entry`); an
    `InvalidArgument` of ``hyperparams`` names the first thing wrong."""
    try:
        import yaml
    except ImportError:
        raise InvalidArgument(
            "hyperparams", "reading an rl-zoo3 file needs PyYAML: pip install -c constraints.txt -e '.[zoo]'"
        ) from None
    from twsbr_gym.inputs import read_text

    try:
        text = read_text(path, "rl-zoo3 hyperparameter file")
    except ValueError as exc:
        raise InvalidArgument("hyperparams", str(exc)) from None
    try:
        data = yaml.load(text, Loader=_once_each_loader(yaml))  # noqa: S506 - a SafeLoader that refuses twin keys
    except _TwiceGiven as exc:
        raise InvalidArgument(
            "hyperparams", f"{path} gives the key {exc} twice (YAML would keep the last one silently)"
        ) from None
    except yaml.YAMLError as exc:
        raise InvalidArgument("hyperparams", f"{path} is not YAML ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise InvalidArgument("hyperparams", f"{path} nests too deeply for a hyperparameter file") from None
    if not within_size(data, MAX_EXPANDED_VALUES):  # aliases of aliases: a few hundred bytes, gigabytes when used
        raise InvalidArgument(
            "hyperparams", f"{path} expands (through its YAML aliases) to more than {MAX_EXPANDED_VALUES:,} values"
        )
    if not isinstance(data, dict) or ENV_ID not in data:
        raise InvalidArgument(
            "hyperparams",
            f"{path} has no {ENV_ID!r} entry (rl-zoo3's format: {ENV_ID}: {{n_timesteps: ..., policy: MlpPolicy, ...}})",
        )
    entry = data[ENV_ID]
    check_entry(entry, algo, where=f"{path}: ")
    return entry


def _constructor_arguments(algo: str) -> list[str]:
    import stable_baselines3

    cls = getattr(stable_baselines3, algo.upper())
    return [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", *SET_BY_RUN, *ZOO_ONLY)]


def _defaults(algo: str) -> dict[str, Any]:
    import stable_baselines3

    cls = getattr(stable_baselines3, algo.upper())
    return {k: p.default for k, p in inspect.signature(cls.__init__).parameters.items() if p.default is not p.empty}


def value_problem(value: Any, default: Any) -> str | None:
    """Why ``value`` cannot stand where SB3's default is ``default``, in words; None if it can.
    A number must be a finite real (never a bool, never NaN); a bool default takes a bool; a whole
    default (an int) takes a whole number or, as SB3's ``train_freq``, a list."""
    if isinstance(value, float) and not math.isfinite(value):
        return "must be a finite number"
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "must be true or false"
    if isinstance(default, int):
        whole = is_number(value) and float(value).is_integer()
        return None if whole or isinstance(value, list) else "must be a whole number"
    if isinstance(default, float):
        return None if is_number(value) else "must be a number"
    if isinstance(default, str):
        return None if isinstance(value, str) or is_number(value) else "must be a number or a string"
    return None


def check_entry(entry: Any, algo: str, where: str = "") -> None:
    """Refuse what the project's loop cannot run as written: unknown keys, rl-zoo3-only keys,
    schedules, another policy, VecNormalize, bad ``env_kwargs`` or ``policy_kwargs``."""
    if algo not in ALGORITHMS:
        raise InvalidArgument.unknown("algo", algo, ALGORITHMS)
    if not isinstance(entry, dict) or not all(isinstance(k, str) for k in entry):
        raise InvalidArgument("hyperparams", f"{where}the {ENV_ID} entry must be a mapping of names to values, got {entry!r}")
    arguments = _constructor_arguments(algo)
    for key, value in entry.items():
        if key in ZOO_ONLY:
            raise InvalidArgument(
                "hyperparams",
                f"{where}{key!r} is rl-zoo3's own (run it with python -m rl_zoo3.train); twsbr train-rl does not take it",
            )
        if key not in ZOO_KEYS and key not in arguments:
            raise InvalidArgument(
                "hyperparams", f"{where}unknown key {key!r} for {algo}; allowed: {', '.join(sorted({*ZOO_KEYS, *arguments}))}"
            )
        if key in SCHEDULED and isinstance(value, str):
            raise InvalidArgument("hyperparams", f"{where}{key}: {value!r} is an rl-zoo3 schedule; twsbr train-rl takes a number")
        if key in ("n_timesteps", "n_envs") and (not is_number(value) or value != int(value) or value < 1):
            raise InvalidArgument("hyperparams", f"{where}{key}: must be a positive whole number, got {value!r}")
        problem = value_problem(value, _defaults(algo).get(key)) if key in arguments else None
        if problem:  # SB3 would take it and fail inside its training loop, with a traceback
            default = _defaults(algo)[key]
            raise InvalidArgument("hyperparams", f"{where}{key}: {problem} (SB3's default: {default!r}), got {value!r}")
    if entry.get("policy", "MlpPolicy") != "MlpPolicy":
        raise InvalidArgument(
            "hyperparams",
            f"{where}policy: twsbr train-rl trains MlpPolicy (--mirror for the mirror policy), got {entry['policy']!r}",
        )
    if entry.get("normalize", False) is not False:
        raise InvalidArgument(
            "hyperparams",
            f"{where}normalize: twsbr train-rl runs without VecNormalize (false or absent), got {entry['normalize']!r}",
        )
    env_kwargs = entry.get("env_kwargs", {})
    if not isinstance(env_kwargs, dict) or not set(env_kwargs) <= set(ENV_KWARGS):
        raise InvalidArgument(
            "hyperparams",
            f"{where}env_kwargs: a mapping of {', '.join(ENV_KWARGS)} "
            f"(the other options are twsbr train-rl's), got {env_kwargs!r}",
        )
    if ("noise_type" in entry) != ("noise_std" in entry) or entry.get("noise_type", "normal") != "normal":
        raise InvalidArgument(
            "hyperparams",
            f"{where}noise_type and noise_std: both, with noise_type 'normal'; got "
            f"{entry.get('noise_type')!r} and {entry.get('noise_std')!r}",
        )
    if "noise_type" in entry and algo == "ppo":
        raise InvalidArgument("hyperparams", f"{where}noise_type: action noise is SAC's and TD3's, not PPO's")
    std = entry.get("noise_std", 0.1)
    if not is_number(std) or not 0 <= std < float("inf"):
        raise InvalidArgument("hyperparams", f"{where}noise_std: must be a number >= 0, got {std!r}")
    if "policy_kwargs" in entry:
        policy_kwargs(entry["policy_kwargs"], where)


def policy_kwargs(value: Any, where: str = "") -> dict[str, Any]:
    """rl-zoo3's ``policy_kwargs`` as a dict: its string form ``"dict(net_arch=[64, 64],
    activation_fn=nn.Tanh)"`` parsed (literals and ``nn.<activation>``), or a mapping of literals."""
    if isinstance(value, dict):
        return _checked_kwargs(dict(value), where)
    if not isinstance(value, str):
        raise InvalidArgument("hyperparams", f"{where}policy_kwargs: a string dict(...) or a mapping, got {value!r}")
    bad = InvalidArgument(
        "hyperparams",
        f"{where}policy_kwargs: {value!r} is not dict(name=literal, ...) with "
        f"activation_fn one of nn.{', nn.'.join(ACTIVATIONS)}",
    )
    try:
        call = ast.parse(value, mode="eval").body
    except SyntaxError:
        raise bad from None
    if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id == "dict" and not call.args):
        raise bad
    out: dict[str, Any] = {}
    for kw in call.keywords:
        if kw.arg is None:
            raise bad
        node = kw.value
        if kw.arg == "activation_fn":
            if not (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id == "nn"
                and node.attr in ACTIVATIONS
            ):
                raise bad
            out[kw.arg] = f"nn.{node.attr}"
            continue
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
            node = ast.Dict(keys=[ast.Constant(k.arg) for k in node.keywords], values=[k.value for k in node.keywords])
        try:
            out[kw.arg] = ast.literal_eval(node)
        except ValueError:
            raise bad from None
    return _checked_kwargs(out, where)


def _checked_kwargs(kwargs: dict[str, Any], where: str) -> dict[str, Any]:
    """Both forms' values as SB3 may take them: an activation by name, a network of a size a model
    may have (`twsbr_gym.controllers.sb3_zip.network_problem`), before SB3 builds anything."""
    from twsbr_gym.controllers.sb3_zip import network_problem

    if "activation_fn" in kwargs:
        name = kwargs["activation_fn"]
        if not isinstance(name, str) or name.removeprefix("nn.") not in ACTIVATIONS:
            raise InvalidArgument(
                "hyperparams", f"{where}policy_kwargs: activation_fn {name!r}; allowed: nn.{', nn.'.join(ACTIVATIONS)}"
            )
    problem = network_problem(kwargs["net_arch"]) if "net_arch" in kwargs else None
    if problem is not None:
        raise InvalidArgument("hyperparams", f"{where}policy_kwargs: {problem}")
    return kwargs


def algorithm_kwargs(entry: dict[str, Any], algo: str) -> dict[str, Any]:
    """The SB3 constructor's keyword arguments of a checked entry (rl-zoo3's own keys removed,
    ``policy_kwargs`` parsed with its activation class, ``train_freq`` a tuple, the noise an
    ``action_noise``)."""
    import numpy as np

    kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if "policy_kwargs" in entry:
        pk = policy_kwargs(entry["policy_kwargs"])
        if "activation_fn" in pk:
            from torch import nn

            pk["activation_fn"] = getattr(nn, str(pk["activation_fn"]).removeprefix("nn."))
        kwargs["policy_kwargs"] = pk
    if "noise_type" in entry:
        from stable_baselines3.common.noise import NormalActionNoise

        kwargs["action_noise"] = NormalActionNoise(np.zeros(1), np.full(1, float(entry["noise_std"])))
    return kwargs


def _record_video(argv: list[str]) -> None:
    """rl-zoo3's ``record_video`` (which has no ``--gym-packages``) with TWSBR-v0 registered."""
    import twsbr_gym  # noqa: F401  (registers TWSBR-v0)

    sys.argv = ["rl_zoo3.record_video", *argv]
    runpy.run_module("rl_zoo3.record_video", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] != "record_video":
        print("usage: python -m twsbr_gym.tuners.rl.zoo record_video --algo ALGO --env TWSBR-v0 -f LOGS ...", file=sys.stderr)
        raise SystemExit(2)
    _record_video(sys.argv[2:])
