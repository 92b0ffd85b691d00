"""The ``twsbr`` console script: Ctrl-C at any moment, even while the commands import, ends with
one line and exit code 130."""

from __future__ import annotations

import sys


def run() -> None:
    try:
        from cli.main import main

        code = main()
    except KeyboardInterrupt:
        print("twsbr: interrupted", file=sys.stderr)
        code = 130
    sys.exit(code)
