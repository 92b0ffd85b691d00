"""How the ``twsbr`` process ends: its exit code, one line and 130 for Ctrl-C however it lands."""

from __future__ import annotations

import sys
from collections.abc import Callable

INTERRUPTED = 130  # 128 + SIGINT, as shells report a run stopped by Ctrl-C


def finish(main: Callable[[], int | None]) -> None:
    """Run ``main`` and end the process with its code: Ctrl-C outside it ends with one line and
    130, a command's own ``SystemExit`` (e.g. 130 once it has saved its state) with its code."""
    try:
        code = main()
    except KeyboardInterrupt:
        print("twsbr: interrupted", file=sys.stderr)
        code = INTERRUPTED
    except SystemExit as exc:
        code = exc.code
    if code == INTERRUPTED:
        _forget_the_interrupt()
    sys.exit(code)


def _forget_the_interrupt() -> None:
    """Keep exit code 130 under ``python -m``.

    CPython marks a KeyboardInterrupt that leaves a string ``exec``/``eval`` (dataclasses and
    namedtuples build their methods that way, so Ctrl-C during an import often lands in one) as
    unhandled, even when a caller catches it; under ``-m`` the interpreter then ends by SIGINT
    (exit -2) instead of with our code. Every string evaluation clears that mark when it starts,
    so one harmless evaluation clears it."""
    exec("None")  # noqa: S102 - a constant, evaluated only for the side effect above
