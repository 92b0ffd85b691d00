"""Control metrics (docs/metrics.md), computed from a recorded `Trajectory`, and the two
rules every evaluation shares: the fall-penalised cost of an episode and what counts as tracking.

All sampled at the control period ``dt``; ``e = x_ref - x``; a step of amplitude ``A`` at ``t0``.
Every function returns one value per sub-env (arrays of shape ``(n,)``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.rollout import Trajectory

__all__ = [
    "ise",
    "iae",
    "itae",
    "settling_time",
    "hitting_time",
    "overshoot",
    "max_tilt",
    "peak_voltage",
    "control_energy",
    "chattering",
    "fall_time",
    "fitness",
    "summarize",
    "penalised_cost",
    "tracked",
    "FALL_PENALTY",
    "FALL_PENALTY_RATE",
    "TRACK_TOLERANCE",
    "METRIC_UNITS",
    "METRIC_NAMES",
    "HIT_FRACTION",
]

FALL_PENALTY = 1000.0
"""What a fall costs at least: more than any upright episode's ISE."""
FALL_PENALTY_RATE = 100.0
"""What each second of the horizon lost to a fall adds [1/s]."""
TRACK_TOLERANCE = 0.02
"""An upright episode tracks if its final |error| is below this [m] (2 % of the 1 m step)."""


def penalised_cost(ise: Any, fell: Any, fall_time: Any, horizon: float) -> Any:
    """``J_e = ISE`` if upright for the whole episode, else
    ``FALL_PENALTY + FALL_PENALTY_RATE (T - t_fall) + ISE(0..t_fall)``: worse than any upright
    episode, but still graded, so a population that starts all-fallen can climb out."""
    return np.where(fell, FALL_PENALTY + FALL_PENALTY_RATE * (horizon - fall_time) + ise, ise)


def tracked(fell: Any, final_error: Any) -> Any:
    """Upright for the whole episode and ``|e(T)| < TRACK_TOLERANCE``."""
    return ~np.asarray(fell, dtype=bool) & (np.asarray(final_error) < TRACK_TOLERANCE)


METRIC_UNITS = {
    "ise": "m^2 s",
    "iae": "m s",
    "itae": "m s^2",
    "settling_time": "s",
    "hitting_time": "s",
    "overshoot": "%",
    "max_tilt": "rad",
    "peak_voltage": "V",
    "control_energy": "V^2 s",
    "chattering": "V/s",
    "fell": "",
    "fall_time": "s",
    "final_error": "m",
    "fitness": "",
}
METRIC_NAMES = {
    "ise": "ISE",
    "iae": "IAE",
    "itae": "ITAE",
    "settling_time": "settling time t_s",
    "hitting_time": "hitting time t_h",
    "overshoot": "overshoot",
    "max_tilt": "max tilt |theta|",
    "peak_voltage": "peak voltage |Va|",
    "control_energy": "control energy",
    "chattering": "chattering",
    "fell": "fell",
    "fall_time": "fall time",
    "final_error": "final error |x_ref - x|",
    "fitness": "fitness (fall-penalised ISE)",
}
"""How tables and figures name each metric (result files keep the keys)."""


def _taken(tr: Trajectory) -> np.ndarray:
    """``(T, n)`` mask of the samples ``k < N`` (the observations before each action taken)."""
    k = np.arange(tr.voltage.shape[0])[:, None]
    return k < tr.steps[None, :]


def ise(tr: Trajectory) -> np.ndarray:
    """``sum_{k<N} e_k^2 dt`` [m^2 s]."""
    return np.sum(np.where(_taken(tr), tr.error[:-1] ** 2, 0.0), axis=0) * tr.dt


def iae(tr: Trajectory) -> np.ndarray:
    return np.sum(np.where(_taken(tr), np.abs(tr.error[:-1]), 0.0), axis=0) * tr.dt


def itae(tr: Trajectory) -> np.ndarray:
    return np.sum(np.where(_taken(tr), tr.t[:-1, None] * np.abs(tr.error[:-1]), 0.0), axis=0) * tr.dt


def settling_time(tr: Trajectory, band: float = 0.02) -> np.ndarray:
    """Smallest ``t - t0`` after which ``|e| <= band |A|`` for the rest of the episode; ``inf``
    if never (or if the robot fell)."""
    tol = band * abs(tr.step_amplitude) if tr.step_amplitude else band
    k0 = int(round(tr.step_time / tr.dt))
    out = np.full(tr.n, np.inf)
    outside = np.abs(tr.error) > tol
    for i in range(tr.n):
        if tr.fell[i]:
            continue
        last = int(tr.steps[i])
        bad = np.flatnonzero(outside[: last + 1, i])
        if bad.size == 0:
            out[i] = 0.0
        elif bad[-1] < last:
            out[i] = max(0.0, (bad[-1] + 1 - k0) * tr.dt)
    return out


HIT_FRACTION = 0.05
"""The hitting time ends when ``|s|`` has fallen to this fraction of its value at the step."""


def hitting_time(tr: Trajectory) -> np.ndarray:
    """The reaching phase's length: the first ``t - t0`` (``t >= t0``) at which the sliding
    variable has fallen to `HIT_FRACTION` of its magnitude at the step, ``|s| <= 0.05
    |s(t0)|`` (0 if ``s(t0) = 0``); NaN for controllers without a sliding variable, ``inf`` if it
    never gets there. (The textbook ``|s| <= phi`` is 0 s in every run here: the boundary layer
    ``phi = 1`` holds the sliding variable from the step on, so it says nothing.)"""
    if tr.sliding is None:
        return np.full(tr.n, np.nan)
    k0 = int(round(tr.step_time / tr.dt))
    out = np.full(tr.n, np.inf)
    for i in range(tr.n):
        s = np.abs(tr.sliding[k0 : int(tr.steps[i]) + 1, i])
        if s.size:
            hits = np.flatnonzero(s <= HIT_FRACTION * s[0])
            if hits.size:
                out[i] = hits[0] * tr.dt
    return out


def overshoot(tr: Trajectory) -> np.ndarray:
    """``max(x - A) / |A|`` in percent (0 if none; 0 for references without a step)."""
    a = tr.step_amplitude
    if not a:
        return np.zeros(tr.n)
    x = np.where(tr.alive(), tr.x, np.nan)
    over = np.nanmax((x - a) * np.sign(a), axis=0) / abs(a) * 100.0
    return np.maximum(over, 0.0)


def max_tilt(tr: Trajectory) -> np.ndarray:
    return np.nanmax(np.where(tr.alive(), np.abs(tr.theta), np.nan), axis=0)


def peak_voltage(tr: Trajectory) -> np.ndarray:
    return np.max(np.where(_taken(tr), np.abs(tr.voltage), 0.0), axis=0)


def control_energy(tr: Trajectory) -> np.ndarray:
    return np.sum(np.where(_taken(tr), tr.voltage**2, 0.0), axis=0) * tr.dt


def chattering(tr: Trajectory) -> np.ndarray:
    """Total variation of the voltage per second [V/s]."""
    taken = _taken(tr)
    dv = np.abs(np.diff(tr.voltage, axis=0)) * (taken[1:] & taken[:-1])
    return dv.sum(axis=0) / np.maximum(tr.steps * tr.dt, tr.dt)


def fall_time(tr: Trajectory) -> np.ndarray:
    """``t`` of the fall [s], NaN if upright for the whole episode."""
    return np.where(tr.fell, tr.steps * tr.dt, np.nan)


def fitness(tr: Trajectory) -> np.ndarray:
    """`penalised_cost` of each episode."""
    return penalised_cost(ise(tr), tr.fell, tr.steps * tr.dt, tr.horizon)


def final_error(tr: Trajectory) -> np.ndarray:
    return np.abs(tr.error[tr.steps, np.arange(tr.n)])


def summarize(tr: Trajectory) -> dict[str, np.ndarray]:
    """Every metric, each an array over sub-envs."""
    return {
        "ise": ise(tr),
        "iae": iae(tr),
        "itae": itae(tr),
        "settling_time": settling_time(tr),
        "hitting_time": hitting_time(tr),
        "overshoot": overshoot(tr),
        "max_tilt": max_tilt(tr),
        "peak_voltage": peak_voltage(tr),
        "control_energy": control_energy(tr),
        "chattering": chattering(tr),
        "fell": tr.fell.copy(),
        "fall_time": fall_time(tr),
        "final_error": final_error(tr),
        "fitness": fitness(tr),
    }


def row(metrics: dict[str, np.ndarray], i: int = 0) -> dict[str, Any]:
    """One sub-env's metrics as JSON-ready Python values (``inf``/NaN become None)."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        val = v[i].item()
        if isinstance(val, float) and not np.isfinite(val):
            val = None
        out[k] = val
    return out
