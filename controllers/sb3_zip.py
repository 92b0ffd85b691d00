"""Loading an SB3 ``model.zip`` without running code from it.

SB3 saves some of a model's attributes (the policy class, its keyword arguments, the spaces, the
schedules, the buffers' classes) cloudpickled inside the zip's ``data`` JSON, and unpickles them
on load: a zip from anywhere can run any code then. Beside each pickle SB3 writes plain text (a
class's module and methods, a space's dtype, shape and bounds, a schedule's value), and SB3's own
``custom_objects`` replaces an entry instead of unpickling it. `custom_objects` builds every
replacement from that plain text, with classes taken only from the packages that define SB3 and
TWSBR policies (`TRUSTED_MODULES`); an entry it cannot rebuild is refused by name. The weights (``*.pth``) are loaded
by SB3 with ``torch.load(weights_only=True)``, which runs no code.

The zip is checked first (`check_archive`): its members and their sizes as the archive states
them, so a small zip of a huge member is refused before anything is decompressed."""

from __future__ import annotations

import ast
import collections
import importlib
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

MAX_MEMBER_BYTES = 512 * 2**20
"""The largest member a model.zip may hold once decompressed (the project's PPO and SAC weights
are well under 1 MiB; a large policy network a few hundred)."""
MAX_DATA_BYTES = 16 * 2**20
"""The largest ``data`` JSON a model.zip may hold (SB3 writes a few tens of kilobytes)."""

TRUSTED_MODULES = (
    "stable_baselines3.common.policies",
    "stable_baselines3.sac.policies",
    "stable_baselines3.td3.policies",
    "stable_baselines3.dqn.policies",
    "stable_baselines3.common.torch_layers",
    "sb3_contrib.common.recurrent.policies",
    "twsbr_gym.controllers.mirror_policy",
    "twsbr_gym.controllers.relative",
    "torch.nn.modules.activation",
)
"""The only modules a policy class, a features extractor or an activation may be taken from:
each is imported only if it is one of these (importing any other module a file names could run
its code)."""

_CLASS = re.compile(r"^<class '([\w.]+)'>$")
_METHOD = re.compile(r"^<function (\w+)\.\w+ at 0x[0-9a-f]+>$")
_SCHEDULE = re.compile(r"^ConstantSchedule\(val=([-+0-9.eE]+)\)$")


READABLE_COMPRESSION = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
"""How a model.zip's members may be stored (SB3 deflates them)."""


def check_archive(path: str | Path) -> None:
    """Refuse a zip whose members, as its directory states them, are larger than a model holds."""
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            if info.flag_bits & 0x1 or info.compress_type not in READABLE_COMPRESSION:
                raise ValueError(f"{path}: its member {info.filename} is encrypted or compressed in a way SB3 never writes")
            limit = MAX_DATA_BYTES if info.filename == "data" else MAX_MEMBER_BYTES
            if info.file_size > limit:
                raise ValueError(
                    f"{path}: its member {info.filename} decompresses to {info.file_size:,} bytes, more than "
                    f"{limit:,}: not an SB3 model of this project's size"
                )


MAX_WIDTH = 4096
"""The widest hidden layer a model's ``net_arch`` may ask for (the project's agents use 64 to 400)."""
MAX_LAYERS = 16
MAX_WEIGHTS = 16 * 2**20
"""The most weights a ``net_arch`` may ask for in all (64 MiB of float32), checked before SB3 builds it."""


def network_problem(net_arch: Any) -> str | None:
    """What is wrong with a ``net_arch`` (a list of widths, or a table of them per network: SB3's
    ``pi``, ``vf``, ``qf``), or None: each width a positive integer of at most `MAX_WIDTH`, at most
    `MAX_LAYERS` layers, at most `MAX_WEIGHTS` weights in all (SB3 allocates them before any check)."""
    nets = net_arch if isinstance(net_arch, dict) else {"": net_arch}
    if not nets or (isinstance(net_arch, dict) and not set(net_arch) <= {"pi", "vf", "qf"}):
        return f"net_arch {str(net_arch)[:60]!r} is not a list of widths or a table of pi, vf, qf lists"
    weights = 0
    for widths in nets.values():
        good = isinstance(widths, list) and len(widths) <= MAX_LAYERS
        if not good or not all(type(w) is int and 0 < w <= MAX_WIDTH for w in widths):
            return f"net_arch {str(net_arch)[:60]!r}: at most {MAX_LAYERS} layers of whole widths 1 to {MAX_WIDTH}"
        weights += sum(a * b for a, b in zip([8, *widths], [*widths, 2], strict=False))
    if weights > MAX_WEIGHTS:
        return f"net_arch {str(net_arch)[:60]!r} asks for {weights:,} weights, more than {MAX_WEIGHTS:,}"
    return None


def _trusted_class(dotted: str, what: str) -> type:
    module, _, name = dotted.rpartition(".")
    if module not in TRUSTED_MODULES:
        raise ValueError(f"its {what} is {dotted}, from a module that is not one of SB3's or this project's policy modules")
    try:
        found = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        raise ValueError(f"its {what} {dotted} cannot be imported here") from None
    if not isinstance(found, type):
        raise ValueError(f"its {what} {dotted} is not a class")
    return found


def _policy_class(entry: dict[str, Any]) -> type:
    """The policy class by its module and the class that owns its methods, as SB3's text says."""
    module = entry.get("__module__")
    owners = {m[1] for v in entry.values() if isinstance(v, str) and (m := _METHOD.match(v))}
    if not isinstance(module, str) or len(owners) != 1:
        raise ValueError("its policy class is not named in the file's plain text")
    from stable_baselines3.common.policies import BasePolicy

    cls = _trusted_class(f"{module}.{owners.pop()}", "policy class")
    if not issubclass(cls, BasePolicy):
        raise ValueError(f"its policy class {cls.__qualname__} is not an SB3 policy")
    return cls


def _value(text: Any, key: str) -> Any:
    """A plain-text value SB3 wrote beside a pickle: a trusted class, or a Python literal."""
    if not isinstance(text, str):
        return text
    if m := _CLASS.match(text):
        return _trusted_class(m[1], key)
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        raise ValueError(f"its policy_kwargs entry {key} ({text[:60]!r}) is neither a literal nor a class") from None


def _array(text: Any, shape: tuple[int, ...], dtype: str) -> np.ndarray:
    values = np.array([float(v) for v in str(text).strip("[]").split()], dtype=dtype)
    if values.size != int(np.prod(shape)):
        raise ValueError(f"a space's bounds {str(text)[:40]!r} do not fit its shape {shape}")
    return values.reshape(shape)


def _box(entry: dict[str, Any]) -> Any:
    from gymnasium.spaces import Box

    if entry.get(":type:") != "<class 'gymnasium.spaces.box.Box'>":
        raise ValueError(f"a space of type {entry.get(':type:')}, not a Box")
    shape_text = entry["_shape"]
    shape = tuple(int(v) for v in (shape_text if isinstance(shape_text, list) else ast.literal_eval(shape_text)))
    dtype = str(entry["dtype"])
    return Box(_array(entry["low"], shape, dtype), _array(entry["high"], shape, dtype), shape, dtype=dtype)


def _schedule(entry: dict[str, Any]) -> Any:
    from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule

    if entry.get(":type:") == "<class 'stable_baselines3.common.utils.ConstantSchedule'>" and "val" in entry:
        return FloatSchedule(ConstantSchedule(float(entry["val"])))  # rl-zoo3 saves its learning rate so
    m = _SCHEDULE.match(str(entry.get("value_schedule", "")))
    if m is None:  # a schedule that is not constant: only training uses it, and it would start anew
        raise ValueError(f"a schedule {entry.get('value_schedule')!r} that is not a constant")
    return FloatSchedule(ConstantSchedule(float(m[1])))


def _train_freq(entry: dict[str, Any]) -> Any:
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    return TrainFreq(1, TrainFrequencyUnit.STEP)  # SB3's default; the file's own is only in the pickle


def _policy_kwargs(entry: dict[str, Any]) -> dict[str, Any]:
    kwargs = {k: _value(v, k) for k, v in entry.items() if not k.startswith(":")}
    problem = network_problem(kwargs["net_arch"]) if "net_arch" in kwargs else None
    if problem is not None:
        raise ValueError(problem)
    return kwargs


REBUILT = {
    "policy_class": _policy_class,
    "policy_kwargs": lambda e: _policy_kwargs(e),
    "observation_space": _box,
    "action_space": _box,
    "lr_schedule": _schedule,
    "learning_rate": _schedule,
    "clip_range": _schedule,
    "clip_range_vf": _schedule,
    "train_freq": _train_freq,
    "rollout_buffer_class": lambda e: None,  # None: SB3's default buffer, made anew
    "replay_buffer_class": lambda e: None,
    "_last_obs": lambda e: None,  # training state: the next learn() resets the env
    "_last_episode_starts": lambda e: None,
    "_last_original_obs": lambda e: None,
    "ep_info_buffer": lambda e: collections.deque(maxlen=100),
    "ep_success_buffer": lambda e: collections.deque(maxlen=100),
}
"""How each entry SB3 may pickle is rebuilt from its plain text."""


def custom_objects(path: str | Path) -> dict[str, Any]:
    """SB3's ``custom_objects`` for ``path``: a replacement for every cloudpickled entry of its
    ``data``, so loading unpickles nothing. Raises ``ValueError`` naming an entry that cannot be
    rebuilt (and so would run code from the file)."""
    check_archive(path)
    with zipfile.ZipFile(path) as z:
        data = json.loads(z.read("data"))
    if not isinstance(data, dict):
        raise ValueError(f"{path}: its data is not a table")
    objects = {}
    for key, entry in data.items():
        if not (isinstance(entry, dict) and ":serialized:" in entry):
            if key == "policy_kwargs" and isinstance(entry, dict) and "net_arch" in entry:  # plain: SB3 takes it as it is
                problem = network_problem(entry["net_arch"])
                if problem is not None:
                    raise ValueError(f"{path}: policy_kwargs: {problem}")
            continue
        if key not in REBUILT:
            raise ValueError(
                f"{path} holds a serialised {key!r}, which cannot be rebuilt from its plain text: refused, "
                "as loading it would run code from the file"
            )
        try:
            objects[key] = REBUILT[key](entry)
            if isinstance(objects[key], collections.deque):  # SB3's statistics window, as the file says
                objects[key] = collections.deque(maxlen=int(data.get("_stats_window_size", 100)))
        except (ValueError, KeyError, TypeError, SyntaxError) as exc:
            raise ValueError(f"{path}: {key}: {exc}; refused, as unpickling it would run code from the file") from None
    return objects
