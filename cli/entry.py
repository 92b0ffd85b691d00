"""The ``twsbr`` console script: Ctrl-C at any moment, even while the commands import, ends with
one line and exit code 130."""

from __future__ import annotations

from collections.abc import Callable

from twsbr_gym.cli.exiting import INTERRUPTED, finish

__all__ = ["run", "INTERRUPTED"]


def _main() -> int:
    from twsbr_gym.cli.main import main  # imported inside the guard: Ctrl-C during the imports is caught too

    return main()


def run(main: Callable[[], int] | None = None) -> None:
    """Run the command line (``twsbr_gym.cli.main.main`` unless given) and end the process with its code."""
    finish(main or _main)
