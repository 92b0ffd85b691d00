"""``python -m twsbr_gym.cli``: the ``twsbr`` command."""

from twsbr_gym.cli.entry import run

run()
