"""``python -m cli``: the ``twsbr`` command."""

from twsbr_gym.cli.entry import run

run()
