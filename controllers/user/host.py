"""A user's law or policy in a process of its own: the suite's process runs none of its code.

`hosted` loads ``PATH.py:NAME`` or ``package.module:NAME`` in its law host (a child process
started on first use, one per law file or module and process: each worker of a run starts its
own, and one law cannot reach another's) and gives
back a stand-in the suite uses as it would the law or policy: a `HostedLaw` (``space``,
``label``, ``observation``, ``build``, ``law_params``, ``voltages``) or a `HostedPolicy`
(``act``, ``reset``, ``control_period``, ``observation``). Each call is one message each way
([`twsbr_gym.controllers.user.wire`][twsbr_gym.controllers.user.wire]): a whole batch of
observations in, its actions out.

Whatever the user's code does in its process (exits, crashes, replaces the suite's modules,
changes signal handlers or limits, prints, sleeps), the run's process is as the suite set it
up, and the run ends in its result or in one line:

- a failure of the code comes back in words ([`twsbr_gym.sandbox.Failed`][twsbr_gym.sandbox.Failed]),
  which the suite's guard puts after whose code it was and where (draw, step);
- the host process ending (an exit, a segfault, a kill) is such a failure: ``ended the process
  it runs in with exit code 3``, ``... by signal SIGSEGV``;
- a call running past [`twsbr_gym.sandbox.time_limit`][twsbr_gym.sandbox.time_limit] has its
  process killed: ``ran 300 s without returning, and was stopped``;
- a reply that is not one (not JSON, arrays not as declared or too large) has it killed too.

The host ends with its requests (this process closing its pipe) or within half a second of
this process's end, however that comes, and ends every process the user's code started first:
it is their subreaper, so a child that moved to a session of its own is still below it.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path
from typing import Any

import numpy as np

import twsbr_gym
from twsbr_gym import sandbox, seal
from twsbr_gym.controllers.user.boot import HIDDEN_VARIABLE
from twsbr_gym.controllers.user.loading import Source
from twsbr_gym.controllers.user.wire import WireError, receive, send
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.sandbox import TIME_LIMIT_VARIABLE, Failed, time_limit

__all__ = ["LawHost", "HostedLaw", "HostedPolicy", "hosted", "law_host", "live"]

WORDS_CHARACTERS = 1000
"""How much of the host's words a message repeats."""
_ROOT = str(Path(twsbr_gym.__file__).resolve().parent.parent)  # where this package is found, for the host too
_ARGUMENTS = ("controller", "policy", "params")


def _words(value: Any) -> str:
    """What the host said, as one line of at most `WORDS_CHARACTERS`."""
    text = re.sub(r"[\x00-\x1f\x7f]+", " ", value if isinstance(value, str) else repr(value)).strip()
    return text if len(text) <= WORDS_CHARACTERS else f"{text[: WORDS_CHARACTERS - 3]}... ({len(text)} characters)"


class LawHost:
    """The child process users' code runs in, and the pipe to it."""

    def __init__(self) -> None:
        requests, self.requests = os.pipe()
        self.replies, replies = os.pipe()
        path = os.environ.get("PYTHONPATH")
        env = {k: v for k, v in os.environ.items() if k != seal.KEY_FILE_VARIABLE}  # a law never seals a file
        env |= {"PYTHONPATH": os.pathsep.join(p for p in (_ROOT, path) if p), HIDDEN_VARIABLE: _run_key()}
        command = [sys.executable, str(Path(__file__).with_name("boot.py")), str(requests), str(replies), str(os.getpid())]
        self.owner, self.ended, self.dropped, self.lock = os.getpid(), None, [], threading.Lock()
        self.process: subprocess.Popen | None = None
        try:
            self.process = subprocess.Popen(
                command, pass_fds=(requests, replies), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=env,
                start_new_session=True,  # a terminal's Ctrl-C is the run's to handle, not the law's
            )  # fmt: skip
        except OSError as exc:
            self.end(f"could not be given a process to run in ({exc})")
        finally:
            os.close(requests)
            os.close(replies)
        sandbox.OWN_PROCESSES.add(self.process.pid)  # a session of its own by design, not a law's escape
        sandbox.become_subreaper()  # what a dead host's law left running comes here, where _stop_all ends it
        reply, _ = self._exchange(None, {}, ())
        if not isinstance(reply.get("ready"), int):
            self.end("had a process that did not start as one")

    def request(self, op: str, header: dict[str, Any], arrays: tuple[np.ndarray, ...] = (), arrays_back: int = 0) -> tuple:
        """One call in the host: ``(reply, arrays)``; the user's failure raised as `Failed`, a
        refusal as `InvalidArgument`."""
        with self.lock:
            reply, out = self._exchange(op, header, arrays)
        if "failed" in reply:
            raise Failed(_words(reply["failed"]))
        refusal = reply.get("refusal")
        if refusal is not None:
            ok = isinstance(refusal, list) and len(refusal) == 2 and refusal[0] in _ARGUMENTS
            raise InvalidArgument(refusal[0], _words(refusal[1])) if ok else Failed("answered with a refusal of no argument")
        if len(out) != arrays_back:
            self.end(f"answered with {len(out)} arrays where {arrays_back} were asked for, and was stopped")
        return reply, out

    def _exchange(self, op: str | None, header: dict[str, Any], arrays: tuple[np.ndarray, ...]) -> tuple:
        if self.ended is not None:
            raise Failed(self.ended)
        if self.owner != os.getpid():
            raise Failed("was loaded in another process (load it again in this one)")
        try:
            if op is not None:
                drop, self.dropped = self.dropped, []
                send(self.requests, {"op": op, "drop": drop, **header}, arrays)
            return receive(self.replies, time.monotonic() + time_limit(), alive=lambda: self.process.poll() is None)
        except TimeoutError:
            self.end(f"ran {time_limit():g} s without returning, and was stopped (the limit is {TIME_LIMIT_VARIABLE})")
        except (EOFError, OSError):
            self.end(self._how_it_ended())
        except WireError as exc:
            self.end(f"broke the process it runs in: its answer was {exc}, and it was stopped")
        except BaseException:  # Ctrl-C mid-call: the pipe is out of step, the host is done
            self.end("was interrupted", raising=False)
            raise

    def _how_it_ended(self) -> str:
        try:
            code = self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            return "closed its end of the pipe, and was stopped"
        if code < 0:
            return f"ended the process it runs in by signal {signal.Signals(-code).name}"
        return f"ended the process it runs in with exit code {code}"

    def end(self, words: str, raising: bool = True) -> None:
        """The host killed (with whatever it started in its session), its pipe closed; from now
        on every call says ``words``."""
        self.ended = words
        if self.process is not None:
            sandbox.kill_descendants(self.process.pid)  # what the law started, wherever it moved
            with contextlib.suppress(OSError):
                os.killpg(self.process.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(timeout=5)
        for fd in (self.requests, self.replies):
            with contextlib.suppress(OSError):
                os.close(fd)
        if raising:
            raise Failed(words)


def _run_key() -> str:
    """The run key's file, made now, for the host to cover before any law runs ("" if there can
    be none: then no law can read one either)."""
    try:
        return str(seal.ensure_key())
    except InvalidArgument:
        return ""


_hosts: dict[str, LawHost] = {}


def law_host(source: str) -> LawHost:
    """The host of the law file or module ``source`` in this process, started if there is none
    (or the last one ended): one per source, so one user's law cannot reach another's."""
    host = _hosts.get(source)
    if host is None or host.owner != os.getpid() or host.ended is not None:
        host = _hosts[source] = LawHost()
    return host


def live(stand_in: Any) -> bool:
    """Whether ``stand_in`` (a `HostedLaw`) still has its host in this process."""
    host = getattr(stand_in, "host", None)
    return isinstance(stand_in, HostedLaw) and any(h is host for h in _hosts.values()) and host.ended is None


def _stop_all() -> None:
    """As this process ends: each host's requests end (it ends what it started, then itself),
    then it and anything left below it go."""
    for host in _hosts.values():
        if host.owner == os.getpid() and host.ended is None:
            with contextlib.suppress(OSError):
                os.close(host.requests)
            with contextlib.suppress(subprocess.TimeoutExpired):
                host.process.wait(timeout=1)
            host.end("was stopped as the run ended", raising=False)
    if any(host.owner == os.getpid() for host in _hosts.values()):
        sandbox.kill_descendants(os.getpid())  # a process a host's law left when its host died, taken in here


def _forget() -> None:
    """A forked child starts its own host: the parent's pipe is not its to use."""
    for host in _hosts.values():
        for fd in (host.requests, host.replies):
            with contextlib.suppress(OSError):
                os.close(fd)
    _hosts.clear()


atexit.register(_stop_all)
os.register_at_fork(after_in_child=_forget)


# ----------------------------------------------------------------------------- the stand-ins
def _checked_channels(value: Any) -> Any:
    if value is None or (isinstance(value, list) and all(isinstance(v, str) for v in value)):
        return value
    raise Failed("answered with observation channels that are not names")


class HostedPolicy:
    """A user's policy (or what a law built) in the host: ``act(obs (n, k)) -> (n,) or (n, 1)``."""

    def __init__(self, host: LawHost, label: str, described: dict[str, Any]):
        handle = described.get("handle")
        if type(handle) is not int:
            raise Failed("answered with no handle")
        self.host, self.label, self.handle = host, label, handle
        self.observation = _checked_channels(described.get("observation"))
        self.control_period = described.get("control_period")
        if described.get("reset") is True:
            self.reset = self._reset
        weakref.finalize(self, host.dropped.append, handle)

    def act(self, obs: Any) -> np.ndarray:
        _, (actions,) = self.host.request("act", {"handle": self.handle, "label": self.label}, (np.asarray(obs, float),), 1)
        return actions

    __call__ = act

    def _reset(self, starts: Any) -> None:
        self.host.request("reset", {"handle": self.handle}, (np.asarray(starts, dtype=bool),))


class HostedLaw:
    """A user's tunable law in the host: its ``space`` (as the host read it, a mapping the
    bridge validates), ``label``, ``observation``, ``build``, ``law_params`` (None: theta
    itself) and, where it has one, its ``voltage`` on rows of states (`voltages`)."""

    def __init__(self, host: LawHost, described: dict[str, Any]):
        handle = described.get("handle")
        if type(handle) is not int or not isinstance(described.get("space"), dict):
            raise Failed("answered with no handle or space")
        self.host, self.handle, self.space = host, handle, described["space"]
        self.label = _words(described.get("label"))
        self.observation = _checked_channels(described.get("observation"))
        self.has_voltage = described.get("voltage") is True
        self.definition = described.get("definition")
        """Where its ``voltage`` is defined, as the host says (`twsbr_gym.controllers.user.compiled` checks it)."""
        self.law_params = self._law_params if described.get("law_params") is True else None
        weakref.finalize(self, host.dropped.append, handle)

    def build(self, theta: np.ndarray, max_voltage: float = MAX_VOLTAGE) -> HostedPolicy:
        label = f"{self.label}.build(...)"
        header = {"handle": self.handle, "max_voltage": float(max_voltage), "label": label}
        reply, _ = self.host.request("build", header, (np.asarray(theta, float),))
        return HostedPolicy(self.host, label, reply)

    def _law_params(self, theta: np.ndarray) -> np.ndarray:
        return self.host.request("law_params", {"handle": self.handle, "label": self.label}, (np.asarray(theta, float),), 1)[1][0]

    def voltages(self, states: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The law's ``voltage`` [V] at each state row with its parameter row."""
        arrays = (np.asarray(states, float), np.asarray(rows, float))
        volts = self.host.request("voltage", {"handle": self.handle}, arrays, 1)[1][0]
        if volts.shape != (len(arrays[0]),):  # one voltage per state, as the host must answer
            raise Failed(f"answered {volts.shape} voltages for {len(arrays[0])} states")
        return volts


def _source(value: Any) -> Source:
    fields = value if isinstance(value, dict) else {}
    ref, path, sha = fields.get("ref"), fields.get("path"), fields.get("sha256")
    hashed = sha is None or re.fullmatch(r"[0-9a-f]{64}", str(sha))
    if not isinstance(ref, str) or not isinstance(path, str | None) or not hashed:
        raise Failed("answered with no source")
    return Source(ref, path, sha)


def hosted(ref: str, want: str) -> tuple[HostedLaw | HostedPolicy, Source]:
    """What ``ref`` names, loaded in the host, and its `Source` as the host hashed it.
    ``want``: ``law`` (a tunable law, else refused) or ``any`` (a law or a policy; a
    zero-argument factory is called there)."""
    where = ref.rpartition(":")[0]
    host = law_host(os.path.abspath(os.path.expanduser(where)) if where.endswith(".py") else where)
    reply, _ = host.request("load", {"ref": ref, "want": want, "cwd": os.getcwd(), "sys_path": list(sys.path)})
    source = _source(reply.get("source"))
    if reply.get("kind") == "law":
        return HostedLaw(host, reply), source
    if reply.get("kind") == "policy" and want == "any":
        return HostedPolicy(host, ref.rpartition(":")[2], reply), source
    raise Failed("answered with neither a law nor a policy")
