"""``twsbr train-ppo``: not yet built (issue: PPO baseline)."""

from __future__ import annotations

from cli.common import fail


def run(ctx) -> None:  # pragma: no cover - placeholder until the PPO issue lands
    fail("train-ppo: the PPO baseline is not in this release yet (it needs the rl extra: pip install 'twsbr-gym[rl]')")
