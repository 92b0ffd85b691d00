"""``python -m cli``: the ``twsbr`` command."""

from cli.entry import run

run()
