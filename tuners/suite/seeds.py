"""The seed spaces of the suite: every Monte-Carlo draw is one scenario built from one integer.

Evaluation draws, training draws, their sensor noise, RL's sub-envs and RL's held-out set each
take integers from their own range, so no draw that tuning or training sees is ever one that
``twsbr evaluate`` judges. A seed is checked here, once, where its integers are made."""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.errors import InvalidArgument, require_integer
from twsbr_gym.scenarios import Scenario, monte_carlo_scenario, monte_carlo_values

__all__ = [
    "EVAL_SEED",
    "DRAW_STRIDE",
    "MAX_DRAWS",
    "MAX_DRAW_SEED",
    "TRAINING_OFFSET",
    "NOISE_OFFSET",
    "PPO_ENV_SEED",
    "HELD_OUT_SEED",
    "noise_seeds",
    "check_draws",
    "draw_integers",
    "evaluation_draw_seeds",
    "training_draw_seeds",
    "draw_values",
    "draws",
]

EVAL_SEED = 10_000

# Every Monte-Carlo draw is one scenario built from one integer (``monte_carlo(1, seed=integer)``).
# Draw k of evaluation seed s is ``s * DRAW_STRIDE + k``, draw k of training seed s is
# ``TRAINING_OFFSET + s * DRAW_STRIDE + k``; with s < MAX_DRAW_SEED and k < MAX_DRAWS the
# evaluation integers lie below 2**62 and the training integers at or above it: no draw that
# tuning sees is ever one that ``twsbr evaluate`` judges. Their sensor noise is seeded apart from
# both (`noise_seeds`).
DRAW_STRIDE = 1_000_003

MAX_DRAWS = 1_000_000

MAX_DRAW_SEED = 2**40

TRAINING_OFFSET = 2**62

NOISE_OFFSET = 2**63
"""The sensor noise of draw ``d`` comes from the env generator seeded ``NOISE_OFFSET + d``: at or
above ``2**63``, apart from every integer that builds a draw's values (all below ``2**63``)."""


PPO_ENV_SEED = 2**61
"""Sub-env ``i`` of a PPO run with seed ``s`` on a task distribution is seeded
``PPO_ENV_SEED + s * 2**20 + i``: above every evaluation draw's integer (``< 2**61``), below
`HELD_OUT_SEED`, and away from the training draws (``>= 2**62``)."""

HELD_OUT_SEED = 2**61 + 2**59
"""Sub-env ``i`` of PPO's held-out evaluation set is seeded ``HELD_OUT_SEED + i`` (every run the
same set)."""


def noise_seeds(draw_seeds: list[int]) -> list[int]:
    """The env seeds of the given draws' sensor noise."""
    return [NOISE_OFFSET + int(d) for d in draw_seeds]


def check_draws(seed: int, start: int, count: int) -> None:
    """Refuse an evaluation seed outside ``[0, 2**40)`` or draws past `MAX_DRAWS` (one line naming
    ``seed`` or ``draws``): the one check, where a run's draws are first made."""
    require_integer("seed", seed, 0, MAX_DRAW_SEED - 1, span="in [0, 2**40)")
    if not (0 <= start and 0 <= count and start + count <= MAX_DRAWS):
        raise InvalidArgument("draws", f"at most {MAX_DRAWS:,} draws per seed, got {start + count:,}")


def draw_integers(seed: int, count: int, start: int = 0) -> list[int]:
    """The integers of evaluation draws ``start .. start + count - 1`` of a seed `check_draws`
    has passed (a chunk of tasks made by ``monte_carlo_tasks``)."""
    return [int(seed) * DRAW_STRIDE + start + k for k in range(count)]


def evaluation_draw_seeds(seed: int, count: int, start: int = 0) -> list[int]:
    """The integers of evaluation draws ``start .. start + count - 1`` of ``seed``, checked."""
    check_draws(seed, start, count)
    return draw_integers(seed, count, start)


def training_draw_seeds(seed: int, count: int) -> list[int]:
    """The integers of the training draws ``0 .. count - 1`` of tuning seed ``seed``."""
    check_draws(seed, 0, count)
    return [TRAINING_OFFSET + int(seed) * DRAW_STRIDE + k for k in range(count)]


def draw_values(draw_seed: int) -> dict[str, Any]:
    """The drawn values of one Monte-Carlo draw
    ([`twsbr_gym.scenarios.monte_carlo_values`][twsbr_gym.scenarios.monte_carlo_values])."""
    return monte_carlo_values(np.random.default_rng(draw_seed))


def draws(draw_seeds: list[int]) -> list[Scenario]:
    """The Monte-Carlo scenarios of the given draw integers (``monte_carlo(1, seed=d)[0]`` each)."""
    return [monte_carlo_scenario(draw_values(d), f"mc-{d}-0", f"Monte-Carlo draw 0 of seed {d}") for d in draw_seeds]
