"""The ``twsbr`` console script: Ctrl-C at any moment, even while the commands import, ends with
one line and exit code 130."""

from __future__ import annotations

import sys
from collections.abc import Callable

INTERRUPTED = 130  # 128 + SIGINT, as shells report a run stopped by Ctrl-C


def run(main: Callable[[], int] | None = None) -> None:
    """Run the command line (``cli.main.main`` unless given) and end the process with its code."""
    try:
        if main is None:
            from cli.main import main
        code = main()
    except KeyboardInterrupt:
        print("twsbr: interrupted", file=sys.stderr)
        code = INTERRUPTED
    except SystemExit as exc:  # a command's own exit, e.g. 130 once it has saved its state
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
