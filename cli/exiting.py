"""How the ``twsbr`` process ends: its exit code, one line and 130 for Ctrl-C however it lands.

SIGTERM (what schedulers, ``docker stop``, ``timeout`` and systemd send) and SIGHUP (a closed
terminal or session) act as Ctrl-C does: they raise ``KeyboardInterrupt`` where the program is,
so every command stops at its safe point, leaves its checkpoint and prints its resume line; the
process then ends with 128 + the signal's number (143 for SIGTERM, 129 for SIGHUP), as a shell
reports a process that signal ended. A second such signal during that shutdown is ignored (the
scheduler's SIGKILL, if it comes, is the hard stop).
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from typing import Any

INTERRUPTED = 130  # 128 + SIGINT, as shells report a run stopped by Ctrl-C
STOPPING_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
"""The signals that stop a run as Ctrl-C does."""

received: list[int] = []
"""The stopping signals this process has received (the first decides the exit code)."""


def _stop(signum: int, frame: Any) -> None:
    received.append(signum)
    if len(received) == 1:
        raise KeyboardInterrupt


def install_signal_handlers() -> None:
    """SIGTERM and SIGHUP raise ``KeyboardInterrupt`` (once), as Ctrl-C does."""
    for sig in STOPPING_SIGNALS:
        signal.signal(sig, _stop)


def exit_code(code: Any) -> Any:
    """The process's exit code: a run stopped by SIGTERM or SIGHUP ends with 128 + its number."""
    if code == INTERRUPTED and received:
        return 128 + received[0]
    return code


class ForgivingStream:
    """A standard stream whose reader may go away (``twsbr ... 2>&1 | head``, a closed terminal):
    the first failed write points the descriptor at ``/dev/null`` and every later one vanishes, so
    nothing that prints (the console, a library's progress bar) can end the run. ``lost`` tells
    whether that happened; every other attribute is the stream's own."""

    def __init__(self, stream: Any):
        self.stream = stream
        self.lost = False

    def write(self, text: str) -> int:
        if not self.lost:
            try:
                return self.stream.write(text)
            except (OSError, ValueError):  # EPIPE, EIO, a closed file
                self._lose()
        return len(text)

    def flush(self) -> None:
        if not self.lost:
            try:
                self.stream.flush()
            except (OSError, ValueError):
                self._lose()

    def _lose(self) -> None:
        from twsbr_gym.streams import silence

        self.lost = True
        try:
            silence(self.stream.fileno())
        except (OSError, ValueError):  # a stream without a descriptor
            pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self.stream, name)


def guard_streams() -> None:
    """Standard streams the process was started without (``2>&-``) are opened on ``/dev/null``
    (otherwise the first file the run opens would take descriptor 2 and receive every message
    meant for stderr), and stdout and stderr become `ForgivingStream` s."""
    import os

    from twsbr_gym.streams import silence

    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        try:
            os.fstat(fd)
        except OSError:
            silence(fd)
            setattr(sys, name, open(fd, "r" if fd == 0 else "w", closefd=False))  # noqa: SIM115
    sys.stdout, sys.stderr = ForgivingStream(sys.stdout), ForgivingStream(sys.stderr)


def finish(main: Callable[[], int | None]) -> None:
    """Run ``main`` and end the process with its code: Ctrl-C outside it ends with one line and
    130, a command's own ``SystemExit`` (e.g. 130 once it has saved its state) with its code; a
    run stopped by SIGTERM or SIGHUP with 143 or 129."""
    guard_streams()
    install_signal_handlers()
    try:
        code = main()
    except KeyboardInterrupt:
        try:
            print("twsbr: interrupted", file=sys.stderr)
        except (OSError, ValueError):  # stderr closed
            pass
        code = INTERRUPTED
    except SystemExit as exc:
        code = exc.code
    from twsbr_gym import sandbox

    sandbox.end()
    if code == INTERRUPTED:
        _forget_the_interrupt()
    raise SystemExit(exit_code(code))  # not sys.exit: a user's code may have replaced it


def _forget_the_interrupt() -> None:
    """Keep exit code 130 under ``python -m``.

    CPython marks a KeyboardInterrupt that leaves a string ``exec``/``eval`` (dataclasses and
    namedtuples build their methods that way, so Ctrl-C during an import often lands in one) as
    unhandled, even when a caller catches it; under ``-m`` the interpreter then ends by SIGINT
    (exit -2) instead of with our code. Every string evaluation clears that mark when it starts,
    so one harmless evaluation clears it."""
    exec("None")  # noqa: S102 - a constant, evaluated only for the side effect above
