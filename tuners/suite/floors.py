"""Each draw's physical floor: the largest push any controller with ``|Va| <= Vmax`` absorbs on
the true plant of that draw, its causal version (one control period late), the bands of push
size falls are counted in, and whether a fall was still recoverable when its push began
([`twsbr_gym.floor`][twsbr_gym.floor] holds the physics)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twsbr_gym.dynamics import linearization
from twsbr_gym.episodes import tabulate
from twsbr_gym.floor import causal_push_limit, mode_of, mode_push_limit, mode_vector, recoverable
from twsbr_gym.params import MAX_VOLTAGE, PlantConstants
from twsbr_gym.rollout import Trajectory
from twsbr_gym.scenarios import PUSH_DURATION, Scenario
from twsbr_gym.task import EnvConfig

__all__ = ["FLOOR_BANDS", "draw_floor", "recoverable_at_onset", "band_name"]


FLOOR_BANDS = (0.0, 0.5, 0.75, 0.9, 1.0, math.inf)
"""Push size as a fraction of each draw's limit: the bands falls are counted in."""


def draw_floor(scenario: Scenario, max_voltage: float) -> dict[str, Any]:
    """One draw's floor on the true plant its episode runs on (payload and mismatch applied, derived
    as the env derives it: [`twsbr_gym.episodes.tabulate`][twsbr_gym.episodes.tabulate]): the push limit [N], the causal
    limit (one control period late, [`twsbr_gym.floor.causal_push_limit`][twsbr_gym.floor.causal_push_limit]), the unstable mode
    ``(lambda, w.b, w.f)`` and its left eigenvector ``w``."""
    config = EnvConfig.build(uncertainties=scenario.uncertainties)
    episode = tabulate(config, config.uncertainties.sample_episode(np.random.default_rng(0), 1))
    plant = PlantConstants(*(float(v[0]) for v in episode.plant))
    mode = mode_of(plant, float(episode.heights[0, 0]))
    limit = mode_push_limit(max_voltage, PUSH_DURATION, mode)
    return {
        "limit": limit,
        "causal": causal_push_limit(limit, mode[0], config.dt),
        "mode": mode,
        "w": mode_vector(linearization(plant)[0])[1],
        "dt": config.dt,
    }


def recoverable_at_onset(tr: Trajectory, j: int, push_time: float, push: float, floor: dict[str, Any]) -> bool | None:
    """Whether sub-env ``j`` could still hold its mode when its push began (None: it fell before)."""
    dt = floor["dt"]
    steps = np.arange(tr.voltage.shape[0]) * dt
    active = np.flatnonzero((steps >= push_time) & (steps < push_time + PUSH_DURATION))
    k0 = int(active[0])
    if tr.steps[j] <= k0:
        return None
    s = np.array([tr.x[k0, j], tr.x_dot[k0, j], tr.theta[k0, j], tr.theta_dot[k0, j]])
    return recoverable(float(floor["w"] @ s), float(tr.voltage[k0, j]), push, floor["mode"], MAX_VOLTAGE, active.size * dt, dt)


def band_name(b: int) -> str:
    """``<0.5``, ``0.5-0.75``, ..., ``>=1``: push size as a fraction of the draw's limit."""
    low, high = FLOOR_BANDS[b], FLOOR_BANDS[b + 1]
    return f">={low:g}" if math.isinf(high) else (f"<{high:g}" if low == 0 else f"{low:g}-{high:g}")
