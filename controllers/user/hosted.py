"""The process a user's code runs in, the other end of
[`twsbr_gym.controllers.user.host`][twsbr_gym.controllers.user.host]:
``python -m twsbr_gym.controllers.user.hosted REQUESTS REPLIES PARENT MODE``, started by
[`twsbr_gym.controllers.user.boot`][twsbr_gym.controllers.user.boot] (``MODE``: ``contained`` in a
namespace of its own, else ``plain``).

It loads the law or policy a request names, keeps what it made under a handle, and answers each
request with one message ([`twsbr_gym.controllers.user.wire`][twsbr_gym.controllers.user.wire]):
what it made, the numbers it computed, ``{"failed": words}`` where the user's code failed (the
words of [`twsbr_gym.sandbox.raised`][twsbr_gym.sandbox.raised]; the suite adds whose and where)
or ``{"refusal": [argument, detail]}`` where what it found is not a law or a policy. Its stdout
is the suite's stderr (a ``print`` in a law never reaches a run's ``--json``); it ends when its
requests end or its parent is gone.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import inspect
import io
import itertools
import math
import os
import signal
import sys
import threading
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.controllers.user.bridge import as_space, parameter_rows
from twsbr_gym.controllers.user.guard import acting, action_problem, control_period_of, declared_channels, reset_function
from twsbr_gym.controllers.user.loading import instance, is_law, load, not_a_law, takes_no_arguments
from twsbr_gym.controllers.user.wire import receive, send
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.sandbox import Failed, become_subreaper, contain, exit_now, kill_descendants, raised, user_code

__all__ = ["main"]

_objects: dict[int, Any] = {}
_handles = itertools.count(1)


def _keep(obj: Any) -> int:
    handle = next(_handles)
    _objects[handle] = obj
    return handle


def _call(fn: Callable[..., Any], *args: Any, hot: bool = False, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``, the user's code: its failure as `Failed` (the words), a refusal
    it raised already worded as it is."""
    words: list[str] = []

    def failure(exc: BaseException) -> str:
        words.append(raised(exc))
        return words[-1]

    try:
        with user_code("policy", failure, hot=hot):
            return fn(*args, **kwargs)
    except InvalidArgument:
        if words:
            raise Failed(words[-1]) from None
        raise


# ----------------------------------------------------------------------------- what a request asks
def _load(header: dict[str, Any], arrays: list[np.ndarray]) -> tuple[dict[str, Any], list[np.ndarray]]:
    os.chdir(header["cwd"])
    sys.path[:] = [p for p in header["sys_path"] if isinstance(p, str)]
    importlib.invalidate_caches()
    ref = header["ref"]
    obj, source = load(ref)
    name = ref.rpartition(":")[2]
    law = instance(obj)
    if is_law(law):
        return {"kind": "law", "handle": _keep(law), "source": source.to_dict(), **_law(law, name, source.sha256)}, []
    if header["want"] == "law":
        raise not_a_law(ref)
    if (inspect.isfunction(obj) or inspect.isclass(obj)) and takes_no_arguments(obj):
        with user_code("controller", lambda exc: f"{ref} {raised(exc)} when called"):
            obj = obj()
    return {"kind": "policy", "source": source.to_dict(), **_policy(obj, name)}, []


def _law(law: Any, name: str, sha256: str | None) -> dict[str, Any]:
    with user_code("controller", lambda exc: f"{name}: reading its space, voltage or label {raised(exc)}"):
        given, voltage, label = law.space, getattr(law, "voltage", None), getattr(law, "label", None)
        rows_of, observation = getattr(law, "law_params", None), getattr(law, "observation", None)
    space = as_space(given, name)
    return {
        "space": {f: list(getattr(space, f)) for f in ("names", "units", "lower", "upper", "defaults")},
        "label": label if isinstance(label, str) and label else name,
        "voltage": callable(voltage),
        "definition": _definition(voltage, sha256) if callable(voltage) and sha256 else None,
        "law_params": callable(rows_of),
        "observation": declared_channels(observation, name),
    }


def _global(value: Any) -> dict[str, Any]:
    """A global a ``voltage`` reads, as the suite may rebuild it: a module, a module's function
    or a number (anything else: only its type, which the suite refuses)."""
    if isinstance(value, types.ModuleType):
        return {"module": value.__name__}
    if type(value) in (int, float, bool):
        return {"number": value if math.isfinite(value) else None}
    for module in ("math", "cmath", "numpy"):
        if getattr(sys.modules.get(module), str(getattr(value, "__name__", "")), None) is value:
            return {"function": [module, value.__name__]}
    return {"other": type(value).__name__}


def _definition(voltage: Any, sha256: str) -> dict[str, Any] | None:
    """Where a law's ``voltage`` is defined in its file, and what the globals it reads are: what
    the suite needs to compile it without running the file
    ([`twsbr_gym.controllers.user.compiled`][twsbr_gym.controllers.user.compiled])."""
    fn = getattr(voltage, "__func__", voltage)
    if not isinstance(fn, types.FunctionType) or fn.__closure__:
        return None
    code = fn.__code__
    try:  # defined in the law's own file (a file of the same bytes: a module loads once per content)
        if hashlib.sha256(Path(code.co_filename).read_bytes()).hexdigest() != sha256:
            return None
    except OSError:
        return None
    names, codes = set(), [code]
    while codes:
        inner = codes.pop()
        names |= set(inner.co_names)
        codes += [c for c in inner.co_consts if isinstance(c, types.CodeType)]
    found = {n: _global(fn.__globals__[n]) for n in sorted(names) if n in fn.__globals__}
    return {"line": code.co_firstlineno, "name": fn.__name__, "globals": found}


def _policy(obj: Any, label: str) -> dict[str, Any]:
    acts = acting(obj, label)
    with user_code("policy", lambda exc: f"{label}: reading its reset, control_period or observation {raised(exc)}"):
        reset, period, observation = reset_function(obj), getattr(obj, "control_period", None), getattr(obj, "observation", None)
    return {
        "handle": _keep((acts, reset)),
        "observation": declared_channels(observation, label),
        "control_period": None if period is None else float(control_period_of(period, label)),
        "reset": reset is not None,
    }


def _build(header: dict[str, Any], arrays: list[np.ndarray]) -> tuple[dict[str, Any], list[np.ndarray]]:
    built = _call(_objects[header["handle"]].build, arrays[0].copy(), max_voltage=float(header["max_voltage"]))
    return _policy(built, header["label"]), []


def _act(header: dict[str, Any], arrays: list[np.ndarray]) -> tuple[dict[str, Any], list[np.ndarray]]:
    acts, _ = _objects[header["handle"]]
    obs = arrays[0].copy()
    actions = _call(lambda: np.asarray(acts(obs)), hot=True)  # an object's __array__ is the policy's code too
    problem = action_problem(header["label"], actions, obs.shape[0])
    if problem is not None:
        raise InvalidArgument("policy", problem)
    return {}, [actions.astype(float)]


def _reset(header: dict[str, Any], arrays: list[np.ndarray]) -> tuple[dict[str, Any], list[np.ndarray]]:
    _, reset = _objects[header["handle"]]
    _call(reset, arrays[0].astype(bool))
    return {}, []


def _law_params(header: dict[str, Any], arrays: list[np.ndarray]) -> tuple[dict[str, Any], list[np.ndarray]]:
    theta = arrays[0].copy()
    given = _call(_objects[header["handle"]].law_params, theta)
    return {}, [parameter_rows(given, theta.shape[0], header["label"])]


def _voltage(header: dict[str, Any], arrays: list[np.ndarray]) -> tuple[dict[str, Any], list[np.ndarray]]:
    voltage, (states, rows) = _objects[header["handle"]].voltage, arrays
    return {}, [np.array([_call(lambda s=s, p=p: float(voltage(*s, p.copy()))) for s, p in zip(states, rows, strict=True)])]


_OPS = {"load": _load, "build": _build, "act": _act, "reset": _reset, "law_params": _law_params, "voltage": _voltage}


def _serve(header: dict[str, Any], arrays: list[np.ndarray]) -> tuple[dict[str, Any], list[np.ndarray]]:
    for handle in header.get("drop", ()):
        _objects.pop(handle, None)
    try:
        return _OPS[header["op"]](header, arrays)
    except Failed as exc:
        return {"failed": str(exc)}, []
    except InvalidArgument as exc:
        return {"refusal": [exc.argument, exc.detail]}, []
    except BaseException as exc:  # noqa: BLE001 - this process's own code, broken by the user's: said, not raised
        return {"failed": f"broke the process it runs in: it {raised(exc)}"}, []


# ----------------------------------------------------------------------------- the process
def _watch_parent(parent: int) -> None:
    """No process of a user's outlives the run: with its parent gone, this process ends, and
    every process below it first."""
    while os.getppid() == parent:
        time.sleep(0.5)
    _end()


def _end() -> None:
    """This process and every process a user's code started below it, gone (the host is their
    subreaper: a child that left for a session of its own is still below it; in a PID namespace
    of its own, its end takes the namespace's every process with it)."""
    kill_descendants(os.getpid())
    exit_now(0) if _contained else os.kill(os.getpid(), signal.SIGKILL)


_contained: list[bool] = []  # this host is the first process of a PID namespace of its own (boot.py)


class _Said(io.TextIOBase):
    """What a law prints, on the run's stderr as it is printed; a stderr that is closed or whose
    reader is gone drops it (a law's ``print`` never fails the run)."""

    def __init__(self, fd: int):
        self.fd = fd

    def writable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self.fd

    def write(self, text: str) -> int:
        with contextlib.suppress(OSError):
            os.write(self.fd, str(text).encode("utf-8", "backslashreplace"))
        return len(text)


def main(argv: list[str] | None = None) -> int:
    *fds, mode = sys.argv[1:] if argv is None else argv
    requests, replies, parent = (int(a) for a in fds)
    if mode == "contained":
        _contained.append(True)
        contain()
    with contextlib.suppress(OSError):
        os.dup2(2, 1)  # what a law prints is the run's stderr, never its stdout
    sys.stdout, sys.stderr = _Said(1), _Said(2)
    become_subreaper()
    if not _contained:  # in a namespace, its waiter watches the command
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    try:
        send(replies, {"ready": os.getpid()})
        while True:
            reply, out = _serve(*receive(requests))
            try:
                send(replies, reply, out)
            except (TypeError, ValueError) as exc:  # a value the user gave that JSON cannot carry
                send(replies, {"failed": f"gave what cannot be sent back ({exc})"})
    finally:  # the suite gone (its pipe closed), or this process's own end: so is everything below it
        _end()


if __name__ == "__main__":
    sys.exit(main())
