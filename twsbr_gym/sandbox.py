"""The process a user's code runs in, kept as the suite set it up.

A law, a factory, a policy or a module from a user is code by design: the suite trusts it with
the machine, not with the run. A command loads such code in a process of its own, the law host
([`twsbr_gym.controllers.user.host`][twsbr_gym.controllers.user.host]), and this module guards
that process, so that its answers stay answers: whatever the code does, the run ends in its
result or in one line naming the code and what it did, with a non-zero exit. (A command's own
process runs no user code; the same checks there cost nothing, as nothing is loaded.) Every call
of such code goes through `user_code`; what it may not do, and what happens when it does:

- raises anything, `SystemExit` included: one line, the code and what it raised;
- calls `os._exit`: refused the same way (`HardExit`), never an exit;
- registers an exit handler (`atexit`): the handler is dropped, the run's end is the suite's;
- starts a thread and returns with it alive: refused; the thread is a daemon, so no exit waits;
- sets an alarm or an interval timer: the timer is cancelled, the code refused;
- changes a signal's handler or the blocked signals: restored, refused;
- changes a resource limit (`RLIMIT_AS`, say): restored as far as the kernel allows, refused;
- changes the umask, the recursion limit, a trace function, the garbage collector, the warning
  filters or numpy's `seterr`: restored, refused;
- moves the process to another process group: moved back where the kernel allows, refused;
- leaves a process running in a group or session of its own, which a kill of the run's group
  would miss: that process is killed, the code refused;
- replaces a function of the modules a run computes and writes through (`json`, `os`, `numpy`,
  this project's own) or an entry of `sys.modules`: restored, refused (checked before every
  file and document the run writes, and in each task's worker);
- runs longer than `USER_CODE_SECONDS` (or `TWSBR_USER_CODE_SECONDS`) in one load, factory,
  build or reset: interrupted (in the main thread), refused.

A change is only looked for where the suite must know it: around each call of a law's load,
build, factory or reset, all of the above; around each batched action (``hot``), only the
cheap ones (threads, timers, the limits that would starve the next step); before the run
writes anything, the modules too (`check`). The checks are on only in a process that has
loaded a user's module (`note_user_module`): the suite's own policies cost nothing.
"""

from __future__ import annotations

import _thread
import atexit
import contextlib
import faulthandler
import gc
import importlib
import os
import signal
import sys
import threading
import time
import types
import warnings
import weakref
from collections.abc import Callable, Iterator
from typing import Any

from twsbr_gym.errors import InvalidArgument, shown

try:
    import resource
except ImportError:  # Windows: no resource limits to watch
    resource = None  # type: ignore[assignment]

__all__ = [
    "user_code", "raised", "HardExit", "Tampered", "Overran", "Failed", "USER_CODE_SECONDS", "TIME_LIMIT_VARIABLE", "time_limit",
    "note_user_module", "check", "changes", "checked", "begin", "arm", "end", "kill_descendants", "become_subreaper",
    "OWN_PROCESSES", "contain", "LONGEST_TIME_LIMIT", "exit_now",
]  # fmt: skip

USER_CODE_SECONDS = 300.0
"""How long one load, factory, build or reset of a user's code may run [s] before it is stopped,
unless the environment variable `TIME_LIMIT_VARIABLE` says otherwise."""
TIME_LIMIT_VARIABLE = "TWSBR_USER_CODE_SECONDS"


def time_limit() -> float:
    """`USER_CODE_SECONDS`, or the number of seconds > 0 that `TIME_LIMIT_VARIABLE` holds."""
    try:
        seconds = float(os.environ[TIME_LIMIT_VARIABLE])
    except (KeyError, ValueError):
        return USER_CODE_SECONDS
    return seconds if 0 < seconds <= LONGEST_TIME_LIMIT else USER_CODE_SECONDS


LONGEST_TIME_LIMIT = 1e9
"""The longest `TIME_LIMIT_VARIABLE` may ask for [s] (32 years; the platform's timers end near 9e9 s)."""


_PR_SET_CHILD_SUBREAPER = 36  # Linux: orphaned descendants are re-parented here, where the checks see them
_ITIMERS = (signal.ITIMER_REAL, signal.ITIMER_VIRTUAL, signal.ITIMER_PROF)
_SIGNALS = tuple(s for s in signal.valid_signals() if s not in (signal.SIGKILL, signal.SIGSTOP) and s < signal.NSIG)
_WATCHED_MODULES = (
    "builtins", "sys", "json", "json.encoder", "json.decoder", "os", "posixpath", "io", "signal", "threading", "atexit",
    "subprocess", "shutil", "tempfile", "pathlib", "time", "math", "pickle", "hashlib", "struct", "zipfile", "csv",
    "fcntl", "scipy.linalg", "gymnasium",
)  # fmt: skip
_WATCHED_PACKAGES = ("twsbr_gym", "numpy", "matplotlib")
_WATCHED_OBJECTS = (("json", "_default_encoder"), ("json", "_default_decoder"))
"""Modules whose functions a run writes and computes through; with every loaded module of
`_WATCHED_PACKAGES` (this project's, numpy's, matplotlib's, imported before a user's module so
that it finds them watched), and the objects of `_WATCHED_OBJECTS` (json's own encoder)."""


class HardExit(SystemExit):
    """``os._exit(code)`` called by a user's code, raised instead of ending the process."""


class Tampered(Exception):
    """What a user's code changed in the process (already put back where that is possible)."""


class Overran(Exception):
    """A user's call ran past `time_limit` and was interrupted."""


class Failed(Exception):
    """A user's call failed in the process it runs in: its message is that failure's words
    (``raised ValueError: ...``, ``called sys.exit(3)``), as `raised` put them there."""


_local = threading.local()  # .depth: how deep the current thread is in user code
_real = {"exit": os._exit, "register": atexit.register, "start": threading.Thread.start}
_user_threads: list[threading.Thread] = []
_loaded: list[str] = []
_baseline: dict[str, Any] = {}  # the modules and the process's state when the first user module loaded
_baseline_limits: list[Any] = []  # the starving limits then: by name, and as `_hot_limits` reads them
_armed: list[bool] = []  # whether this process checks its modules (a command, or a worker of one)
_baseline_clocks: list[tuple] = []  # the interval timers then (a test runner's may be running)


def _inside() -> bool:
    return getattr(_local, "depth", 0) > 0


def _users() -> bool:
    """Whether the calling code is a user's: inside `user_code`, or on a thread other than the main
    one in a process that loaded a user's module (the suite ends no process from a thread)."""
    return _inside() or (bool(_loaded) and threading.current_thread() is not threading.main_thread())


def _exit(code: int = 0) -> None:
    if _users():
        raise HardExit(code)
    _real["exit"](code)


def exit_now(code: int = 0) -> None:
    """End this process at once with ``code``: ``os._exit`` as the suite calls it (never refused)."""
    _real["exit"](code)


def _ender(name: str) -> Callable[..., Any]:
    """``os.<name>`` (``abort``, the ``exec`` family): refused from user code as ``os._exit`` is."""
    real = getattr(os, name)

    def refused(*args: Any, **kwargs: Any) -> Any:
        if _users():
            raise HardExit(f"os.{name}")
        return real(*args, **kwargs)

    refused.__name__ = name
    return refused


for _name in ("abort", "execv", "execve", "execl", "execle", "execlp", "execlpe", "execvp", "execvpe"):
    if hasattr(os, _name):
        setattr(os, _name, _ender(_name))


def _register(func: Callable[..., Any], *args: Any, **kwargs: Any) -> Callable[..., Any]:
    if _inside():
        return func  # dropped: an exit handler of user code would speak or exit after the run's last word
    return _real["register"](func, *args, **kwargs)


def _start(thread: threading.Thread) -> None:
    if _inside():
        thread.daemon = True  # no exit waits on it
        _user_threads.append(thread)
    _real["start"](thread)


os._exit, atexit.register, threading.Thread.start = _exit, _register, _start  # type: ignore[method-assign]


def _forked_child() -> None:
    """A forked child (the figure worker, or one a law forks) is on its own: its ``os._exit`` ends
    it, and it checks nothing against the parent's record (it sets its own signal handlers)."""
    _local.depth = 0
    _user_threads.clear()
    _loaded.clear()
    _baseline.clear()
    _baseline_limits.clear()
    _baseline_clocks.clear()
    _armed.clear()


os.register_at_fork(after_in_child=_forked_child)


class _Anchor:
    """Lives as long as the process: its finalizer registers weakref's own exit handler now, not
    inside user code (where it would be dropped)."""


_ANCHOR = _Anchor()
weakref.finalize(_ANCHOR, lambda: None)


# ----------------------------------------------------------------------------- guarding one call
@contextlib.contextmanager
def user_code(argument: str, failure: Callable[[BaseException], str], hot: bool = False) -> Iterator[None]:
    """Around a call of code the project did not write (a user's law, factory, policy or module):
    whatever it raises, `SystemExit`, `GeneratorExit` and any other `BaseException` included,
    and whatever it changes of the process (the table above), becomes one
    ``InvalidArgument(argument, failure(exc))``, so no user code ends a run with its own exit
    code, a traceback, a hang or nothing at all. Ctrl-C (`KeyboardInterrupt`) stays Ctrl-C, and
    a refusal of the law already worded (an `InvalidArgument` of ``argument``, ``policy`` or
    ``controller``) passes as it is; one the law raised of another argument (``seed``, say) is the
    law's failure too, not the option's. ``hot``: a call made every control step (the cheap
    checks only, and no time limit)."""
    folder = _cwd()
    clocks = _clocks() if _loaded else ()  # the timers as the call finds them (a test runner's may run)
    before = None if hot or not _loaded else _state()
    outermost = not _inside() and threading.current_thread() is threading.main_thread()
    call, seconds = _WATCHDOG.watch() if outermost and not hot else (0, 0.0)
    overran = False
    try:
        _local.depth = getattr(_local, "depth", 0) + 1
        try:
            yield
        finally:
            _local.depth -= 1
            faulthandler.cancel_dump_traceback_later()  # a dump-and-exit timer of the law's would end the run
            overran = bool(call) and _WATCHDOG.release(call)
            changed = _put_back(before, clocks) if _loaded else []
        if overran:  # it returned as the limit passed
            raise Overran(f"{seconds:g} s")
        if changed:
            raise Tampered("; ".join(changed))
    except KeyboardInterrupt:
        if overran:
            raise InvalidArgument(argument, failure(Overran(f"{seconds:g} s"))) from None
        raise
    except InvalidArgument as exc:
        if exc.argument in (argument, "policy", "controller"):  # a refusal of the law already, worded
            raise
        raise InvalidArgument(argument, failure(exc)) from None  # the law's own, of some argument of ours
    except BaseException as exc:  # noqa: BLE001 - the user's code: every way out is its failure
        raise InvalidArgument(argument, failure(exc)) from None
    finally:
        if folder is not None and _cwd() != folder:  # the run's relative paths mean what they meant before
            os.chdir(folder)


class _Watchdog:
    """One thread of the suite's, per process, that interrupts the main thread (as Ctrl-C would)
    when the call it watches runs past `time_limit` seconds, and says which call it was."""

    def __init__(self) -> None:
        self._ready = threading.Condition()
        self._deadline: float | None = None
        self._call, self._fired, self._pid = 0, 0, 0
        self._ignored: Any = None

    def watch(self) -> tuple[int, float]:
        """Start watching a call: its token and its limit in seconds. Where Ctrl-C is ignored (a job
        started in the background, under nohup or a scheduler) Python's own handler stands in for
        the call, so that the interrupt lands; `release` puts the ignoring back."""
        seconds = time_limit()
        self._ignored = signal.getsignal(signal.SIGINT)
        if not callable(self._ignored):
            signal.signal(signal.SIGINT, signal.default_int_handler)
        with self._ready:
            if self._pid != os.getpid():  # the first call here (or in a forked child): the thread starts
                self._pid = os.getpid()
                _real["start"](threading.Thread(target=self._run, name="twsbr-watchdog", daemon=True))
            self._call += 1
            self._deadline = time.monotonic() + seconds
            self._ready.notify()
            return self._call, seconds

    def release(self, call: int) -> bool:
        """Stop watching ``call``; whether it was interrupted for running too long."""
        with self._ready:
            if self._call == call:
                self._deadline = None
            fired = self._fired == call
        if not callable(self._ignored):
            signal.signal(signal.SIGINT, self._ignored if self._ignored is not None else signal.SIG_DFL)
        return fired

    def _run(self) -> None:
        with self._ready:
            while True:
                if self._deadline is None:
                    self._ready.wait()
                elif (left := self._deadline - time.monotonic()) > 0:
                    self._ready.wait(left)
                else:
                    self._fired, self._deadline = self._call, None
                    _thread.interrupt_main()


_WATCHDOG = _Watchdog()


def raised(exc: BaseException) -> str:
    """``SystemExit(0)`` as a failure's words: its type and message (``sys.exit`` with its code);
    a `Tampered` says what the code changed."""
    if isinstance(exc, Failed):
        return str(exc)
    if isinstance(exc, HardExit) and isinstance(exc.code, str):
        return f"called {exc.code}, which ends the process"
    if isinstance(exc, SystemExit):
        return f"called {'os._exit' if isinstance(exc, HardExit) else 'sys.exit'}({shown(exc.code)})"
    try:
        text = str(exc)
    except BaseException:  # noqa: BLE001 - an exception whose own __str__ fails: its type says enough
        text = "(its message could not be made)"
    if len(text) > 300:
        text = f"{text[:297]}... ({len(text)} characters)"
    if isinstance(exc, Tampered):
        return f"changed the process it runs in: it {text}"
    if isinstance(exc, Overran):
        return f"ran {text} without returning, and was stopped (the limit is {TIME_LIMIT_VARIABLE})"
    return f"raised {type(exc).__name__}: {text}" if text else f"raised {type(exc).__name__}"


def _cwd() -> str | None:
    try:
        return os.getcwd()
    except OSError:  # the working folder was removed
        return None


# ----------------------------------------------------------------------------- the state of one call
def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_STARVING_LIMITS = ("RLIMIT_AS", "RLIMIT_DATA", "RLIMIT_STACK", "RLIMIT_CPU", "RLIMIT_FSIZE")
"""The limits that would abort or kill the run's own next step (an allocation, a compile, a
write): checked after every call, hot ones too. The others fail as errors the run can still
blame on the code (`changes`)."""


def _limits(names: tuple[str, ...] | None = None) -> dict[str, tuple[int, int]]:
    if resource is None:
        return {}
    found = {}
    for name in names or dir(resource):
        if name.startswith("RLIMIT_") and hasattr(resource, name):
            with contextlib.suppress(OSError, ValueError):
                found[name] = resource.getrlimit(getattr(resource, name))
    return found


def _set_limit(name: str, value: tuple[int, int]) -> None:
    with contextlib.suppress(OSError, ValueError):
        resource.setrlimit(getattr(resource, name), value)


def _numpy_errors() -> dict[str, str] | None:
    numpy = sys.modules.get("numpy")
    return numpy.geterr() if isinstance(numpy, type(sys)) else None


def _state() -> dict[str, Any]:
    """What a law's load, build, factory or reset may not change (compared after the call)."""
    return {
        "handlers": {s: signal.getsignal(s) for s in _SIGNALS},
        "mask": signal.pthread_sigmask(signal.SIG_BLOCK, []),
        "limits": _limits(),
        "umask": _umask(),
        "recursion": sys.getrecursionlimit(),
        "trace": (sys.gettrace(), sys.getprofile()),
        "gc": gc.isenabled(),
        "warnings": list(warnings.filters),
        "numpy": _numpy_errors(),
        "group": os.getpgrp(),
    }


def _put_back(before: dict[str, Any] | None, clocks: tuple) -> list[str]:
    """What the call changed, each put back where that is possible: always its timers (against
    ``clocks``, `_clocks` before the call) and threads; with ``before`` (not a hot call) the rest
    of `_state` and its escaped processes."""
    if before is None:
        return _put_back_hot(clocks)
    changed = _timers(clocks) + _threads()
    after = _state()
    for key, restore in _RESTORE.items():
        if after[key] != before[key]:
            changed.append(restore(before[key], after[key]))
    return changed + _escaped()


def _put_back_hot(clocks: tuple) -> list[str]:
    """`_put_back` of a hot call, a few microseconds: timers, threads, the starving limits."""
    changed = _timers(clocks) if _clocks() != clocks else []
    if _user_threads:
        changed += _threads()
    if _baseline_limits and _hot_limits() != _baseline_limits[1]:
        changed.append(_limit(_baseline_limits[0], _limits(_STARVING_LIMITS)))
    return changed


def _hot_limits() -> list[tuple[int, int]]:
    return [resource.getrlimit(r) for r in _STARVING_RESOURCES]


_STARVING_RESOURCES = [getattr(resource, n) for n in _STARVING_LIMITS if hasattr(resource, n)] if resource else []


def _clocks() -> tuple[tuple[float, float], ...]:
    """The three interval timers: ``(seconds left, interval)`` each."""
    return tuple(signal.getitimer(which) for which in _ITIMERS)


def _timers(before: tuple, since_load: bool = False) -> list[str]:
    """The timers set, re-armed or stopped since ``before`` (`_clocks`), each put back as it was
    (a countdown only shrinks: one that grew was set again). ``since_load``: only a timer set
    where there was none (between calls, another's timer may be re-armed by its owner)."""
    changed = []
    for which, (was, every), (now, now_every) in zip(_ITIMERS, before, _clocks(), strict=True):
        new = now > 0 and was == 0
        if new or (not since_load and (now_every != every or now > was or (was > 0 and now == 0))):
            signal.setitimer(which, was, every)
            changed.append(
                "set a timer (signal.alarm or setitimer), now cancelled" if new else "changed a timer it did not set (put back)"
            )
    return changed[:1]


def _threads() -> list[str]:
    alive = [t for t in _user_threads if t.is_alive()]
    _user_threads.clear()  # said once: a daemon, it ends with the process
    return [f"left the thread {t.name!r} running (a law returns with its threads finished)" for t in alive[:1]]


def _handlers(before: dict[int, Any], after: dict[int, Any]) -> str:
    moved = [s for s in before if after[s] != before[s]]
    if threading.current_thread() is threading.main_thread():
        for s in moved:
            with contextlib.suppress(OSError, ValueError, TypeError):
                signal.signal(s, before[s] if before[s] is not None else signal.SIG_DFL)
    return f"changed the handler of {', '.join(signal.Signals(s).name for s in moved)} (restored)"


def _mask(before: set[int], after: set[int]) -> str:
    signal.pthread_sigmask(signal.SIG_SETMASK, before)
    return "changed the blocked signals (restored)"


def _limit(before: dict[str, tuple[int, int]], after: dict[str, tuple[int, int]]) -> str:
    moved = sorted(k for k in before if after.get(k) != before[k])
    for name in moved:
        _set_limit(name, before[name])
    kept = [k for k in moved if _limits().get(k) != before[k]]
    return f"changed the resource limit {', '.join(moved)}" + (
        f" ({', '.join(kept)} could not be restored)" if kept else " (restored)"
    )


def _numpy(before: dict[str, str] | None, after: dict[str, str] | None) -> str:
    if before is not None and isinstance(sys.modules.get("numpy"), type(sys)):
        sys.modules["numpy"].seterr(**before)
    return "changed numpy's floating-point error handling, np.seterr (restored)"


def _group(before: int, after: int) -> str:
    with contextlib.suppress(OSError):
        os.setpgid(0, before)
    return "moved the process to another process group" + (" (moved back)" if os.getpgrp() == before else "")


def _restoring(setter: Callable[[Any], Any], words: str) -> Callable[[Any, Any], str]:
    def restore(before: Any, after: Any) -> str:
        setter(before)
        return words

    return restore


def _filters(before: list[Any]) -> None:
    warnings.filters[:] = before
    warnings._filters_mutated()  # type: ignore[attr-defined]


_RESTORE: dict[str, Callable[[Any, Any], str]] = {
    "handlers": _handlers,
    "mask": _mask,
    "limits": _limit,
    "umask": _restoring(os.umask, "changed the umask (restored)"),
    "recursion": _restoring(sys.setrecursionlimit, "changed the recursion limit (restored)"),
    "trace": _restoring(lambda t: (sys.settrace(t[0]), sys.setprofile(t[1])), "set a trace or profile function (removed)"),
    "gc": _restoring(lambda on: gc.enable() if on else gc.disable(), "switched the garbage collector (restored)"),
    "warnings": _restoring(_filters, "changed the warning filters (restored)"),
    "numpy": _numpy,
    "group": _group,
}


_KEPT_FOR_THE_RUN = ("handlers", "mask", "limits", "umask", "recursion", "trace", "gc", "numpy", "group")
"""What must be as it was when the first user module loaded whenever the run writes (the warning
filters are left out: the run itself sets some around its own steps)."""


# ----------------------------------------------------------------------------- escaped processes
def kill_descendants(pid: int) -> None:
    """Kill (SIGKILL) every process below ``pid``, whatever group or session it moved to (those a
    subreaper ``pid`` took in included)."""
    for child in _descendants(pid):
        with contextlib.suppress(OSError):
            os.kill(child, signal.SIGKILL)


_contained: list[bool] = []


def contain() -> None:
    """This process is the first of a PID namespace of its own (a law host): whatever it starts
    ends with it, so no process is looked for below it (and ``/proc`` numbers another namespace's)."""
    _contained[:] = [True]


def _descendants(pid: int) -> list[int]:
    if _contained:
        return []
    found, todo = [], [pid]
    while todo:
        parent = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{parent}/task")
        except OSError:
            continue
        for task in tasks:
            try:
                with open(f"/proc/{parent}/task/{task}/children") as f:
                    children = [int(c) for c in f.read().split()]
            except OSError:
                continue
            children = [c for c in children if c not in OWN_PROCESSES]  # a law host watches its own
            found += children
            todo += children
    return found


OWN_PROCESSES: set[int] = set()
"""Processes the suite started in a session of their own (a law host): neither they nor their
descendants are a law's escape here (each host checks its own)."""


def _stat(pid: int) -> tuple[str, str, int, int] | None:
    """A process's name, state, group and session, from ``/proc`` (None once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return None
    name, rest = text[text.index("(") + 1 : text.rindex(")")], text[text.rindex(")") + 2 :].split()
    return name, rest[0], int(rest[2]), int(rest[3])


def _escaped() -> list[str]:
    """Descendants in a process group or session other than the run's (a kill of the run's group
    would miss them): killed, and named."""
    if not sys.platform.startswith("linux"):
        return []
    group, session, named = os.getpgrp(), os.getsid(0), []
    for pid in _descendants(os.getpid()):
        stat = _stat(pid)
        if stat is None or stat[1] in "ZX" or (stat[2] == group and stat[3] == session):
            continue
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
        named.append(f"left the process {pid} ({stat[0]}) running outside the run's process group (killed)")
    return named[:1]


# ----------------------------------------------------------------------------- the run's modules
def _watched() -> list[tuple[str, Any, str, Any]]:
    """Every function, class and module of the watched modules and of their classes, with where
    it lives: ``(name, container, key, value)``; a function's code, defaults and keyword defaults
    too (a law may swap the body and keep the function)."""
    names = [*_WATCHED_MODULES, *sorted(n for n in sys.modules if n.split(".")[0] in _WATCHED_PACKAGES)]
    entries = [(f"{m}.{k}", sys.modules[m], k, getattr(sys.modules[m], k)) for m, k in _WATCHED_OBJECTS if m in sys.modules]
    for name in dict.fromkeys(names):
        module = sys.modules.get(name)
        if not isinstance(module, type(sys)):
            continue
        for key, value in list(vars(module).items()):
            if key.startswith("__") or not _tracked(value):
                continue
            entries += [(f"{name}.{key}", module, key, value), *_insides(f"{name}.{key}", value)]
            if isinstance(value, type) and value.__module__ == name:
                for k, v in list(vars(value).items()):
                    if not k.startswith("__") and _tracked(v):
                        entries += [(f"{name}.{key}.{k}", value, k, v), *_insides(f"{name}.{key}.{k}", v)]
    return entries


def _insides(name: str, value: Any) -> list[tuple[str, Any, str, Any]]:
    """A Python function's code and defaults as watched entries (its keyword defaults as a copy)."""
    if not isinstance(value, types.FunctionType):
        return []
    kw = dict(value.__kwdefaults__) if value.__kwdefaults__ is not None else None
    return [
        (name, value, "__code__", value.__code__),
        (name, value, "__defaults__", value.__defaults__),
        (name, value, "__kwdefaults__", kw),
    ]


def _tracked(value: Any) -> bool:
    return callable(value) or isinstance(value, property | classmethod | staticmethod | type(sys))


def begin() -> None:
    """A command starts: what it loads from here on is watched against the process as it is now."""
    _loaded.clear()
    for saved in _baseline.get("fds", {}).values():
        with contextlib.suppress(OSError):
            os.close(saved)
    _baseline.clear()
    _baseline_limits.clear()
    _baseline_clocks.clear()
    _armed[:] = [True]


def arm() -> None:
    """Watch the modules in this process too (a worker running the run's tasks)."""
    _armed[:] = [True]


def become_subreaper() -> None:
    """Linux: the descendants this process orphans (a double fork, a ``setsid``) are re-parented
    to it, where `kill_descendants` and the checks find them."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_CHILD_SUBREAPER, 1)


def note_user_module(ref: str) -> None:
    """``ref``, a user's module, is about to be loaded (or was, earlier): from now on this process
    checks what user code changes; the first time, its modules are recorded as they are."""
    if not _loaded:
        become_subreaper()
    if not _baseline_limits:
        _baseline_limits[:] = [_limits(_STARVING_LIMITS), _hot_limits()]
        _baseline_clocks[:] = [_clocks()]
    if ref not in _loaded:
        _loaded.append(ref)
    if _armed and not _baseline:
        for name in ("matplotlib.figure", "matplotlib.backends.backend_agg"):  # watched before any law can reach them
            with contextlib.suppress(ImportError):
                importlib.import_module(name)
        fds = {fd: os.dup(fd) for fd in (1, 2) if _open(fd)}
        _baseline.update(modules=dict(sys.modules), watched=_watched(), state=_state(), fds=fds, stderr=sys.stderr)


def _open(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return False
    return True


def changes() -> list[str]:
    """What user code has changed of the process since the run recorded it, each put back: the
    watched modules' functions, ``sys.modules``, timers, threads, escaped processes."""
    if not _loaded:
        return []
    changed = _timers(_baseline_clocks[0], since_load=True) if _baseline_clocks else []
    changed += _threads() + _escaped()
    for name, module in _baseline.get("modules", {}).items():
        if sys.modules.get(name) is not module:
            sys.modules[name] = module
            changed.append(f"replaced sys.modules[{name!r}] (restored)")
    if "state" in _baseline:
        now = _state()
        for key in _KEPT_FOR_THE_RUN:
            if now[key] != _baseline["state"][key]:
                changed.append(_RESTORE[key](_baseline["state"][key], now[key]))
    for name, container, key, value in _baseline.get("watched", ()):
        now = getattr(container, key, None) if key.startswith("__") else vars(container).get(key)
        if (now != value) if key == "__kwdefaults__" else (now is not value and not (key == "__defaults__" and now == value)):
            setattr(container, key, dict(value) if key == "__kwdefaults__" and value is not None else value)
            changed.append(f"replaced {name}{'' if key == 'value' or not key.startswith('__') else '.' + key} (restored)")
    changed += _streams() + [problem for watch in WATCHES for problem in watch()]
    if changed and "state" in _baseline:
        _baseline["state"] = _state()  # a change that cannot be put back (a new session, a hard limit) is said once
    return changed


def _streams() -> list[str]:
    """Descriptors 1 and 2 and ``sys.stderr`` as the run had them: put back, and said."""
    changed = []
    for fd, saved in _baseline.get("fds", {}).items():
        try:
            same = os.path.samestat(os.fstat(fd), os.fstat(saved))
        except OSError:
            same = False
        if not same:
            os.dup2(saved, fd)
            changed.append(f"closed or redirected descriptor {fd} (restored)")
    if "stderr" in _baseline and sys.stderr is not _baseline["stderr"]:
        sys.stderr = _baseline["stderr"]
        changed.append("replaced sys.stderr (restored)")
    return changed


WATCHES: list[Callable[[], list[str]]] = []
"""Further checks a front end adds (the CLI: that its lock on the run's folder is still held);
each returns what user code broke, in words."""


def check() -> None:
    """Before the run writes a file or its document: refuse (``InvalidArgument`` of
    ``controller``) if user code has changed the process, naming the code and the change."""
    changed = changes()
    if changed:
        more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
        who = ", ".join(_loaded)
        raise InvalidArgument("controller", f"{who} changed the process it runs in: it {'; '.join(changed[:3])}{more}")


def end() -> None:
    """As the process ends: no process a user's code left outside the run's group outlives it,
    and what it changed is put back (its exit code is the run's)."""
    if _loaded:
        changes()


def checked(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` in a worker of the run, checked (`check`) before its result goes back."""
    arm()
    result = fn(*args)
    check()
    return result
