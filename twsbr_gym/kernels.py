"""The vector env's step as one compiled loop: the very same formulas compiled with numba.

:func:`step_batch` is the vector env's whole step (the amplifier's command and the actuator's
delay, the dynamics of :func:`twsbr_gym.dynamics.make_dynamics` on ``math.sin``/``math.cos``, the
reference, the outcome and reward of :func:`twsbr_gym.task.make_step_rule`, the observation and
the info arrays, and the autoreset of a plain sub-env) in one compiled loop over sub-envs, on
numba's threads for large batches; without numba, or with
``TWSBR_NUMBA=0``, it takes the numpy path (:data:`twsbr_gym.dynamics.BATCHED`,
:data:`twsbr_gym.task.BATCHED_RULE`). The compiled path is tested equal to 1e-12 against the numpy
and scalar paths. :func:`compiled_rule` hands the same pieces to compiled loops elsewhere (the
tuners' episode kernel).
"""

from __future__ import annotations

import functools
import math
import os
import threading
from typing import Any, NamedTuple

import numpy as np

from twsbr_gym import jit
from twsbr_gym.dynamics import BATCHED, Dynamics, make_dynamics
from twsbr_gym.params import PlantConstants
from twsbr_gym.task import BATCHED_RULE, StepRule, float_step_rule

__all__ = ["step_batch", "Amplifier", "StartTilts", "delay_line", "compiled_step", "compiled_dynamics", "compiled_rule",
           "numba_available", "use_numba", "Weights"]


@functools.cache
def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def use_numba() -> bool:
    """Whether the kernels take the compiled path (numba installed and ``TWSBR_NUMBA`` != 0)."""
    return os.environ.get("TWSBR_NUMBA", "1") != "0" and numba_available()


# ----------------------------------------------------------------------------- compiled pieces
def compiled_dynamics() -> Dynamics:
    """:func:`twsbr_gym.dynamics.make_dynamics` on ``math.sin``/``math.cos``, compiled by numba
    (cached on disk, :mod:`twsbr_gym.jit`)."""
    return make_dynamics(math.sin, math.cos, jit=jit.njit(error_model="numpy"))


def compiled_rule() -> StepRule:
    """:func:`twsbr_gym.task.float_step_rule`, compiled by numba (cached on disk)."""
    return float_step_rule(jit=jit.njit(error_model="numpy"))


class Weights(NamedTuple):
    """:class:`twsbr_gym.task.RewardWeights` as numba sees it (same field names)."""

    tilt_scale: float
    action_weight: float
    tracking_weight: float
    tracking_scale: float

    @classmethod
    def of(cls, w: Any) -> Weights:
        return cls(w.tilt_scale, w.action_weight, w.tracking_weight, w.tracking_scale)


# ----------------------------------------------------------------------------- one vector-env step
_step: dict[bool, Any] = {}
PARALLEL_LOCK = threading.Lock()
"""Held around every parallel compiled call: numba's default (workqueue) threading layer is not thread-safe."""
PARALLEL_MIN_ENVS = 512
"""Batches of at least this many sub-envs are stepped on all of numba's threads (``prange``): each
sub-env is computed alone, so the result is the same on any number of threads."""


def compiled_step(parallel: bool) -> Any:
    """The compiled step loop (the numba dispatcher; on numba's threads if ``parallel``), built
    once per process and loaded from the disk cache where it is (:mod:`twsbr_gym.jit`)."""
    if parallel not in _step:
        _step[parallel] = _build_step(parallel)
    return _step[parallel]


def _build_step(parallel: bool):
    import numba

    prange = numba.prange
    dyn = compiled_dynamics()
    rule = compiled_rule()
    command, judge = rule.command, rule.judge

    def step(x, xd, th, thd, action, max_voltage, voltage_limit, dead_zone, delay, fifo, force, moment,
             beta, ml, j, a, ke, r, g, coupling, k, restart, draw_starts, start_tilts, next_start, table, rows, dt,
             substeps, tilt_limit, error_limit, w, max_steps,
             obs, rew, term, trunc, fallen, lost, blown, error, volt, saturated, t):
        for i in prange(x.shape[0]):
            f = lo = b = False
            rw = 0.0
            ri = rows[i]
            act, v = command(action[i], max_voltage, voltage_limit[i], dead_zone[i])
            saturated[i] = abs(action[i]) > 1.0 or abs(act * max_voltage) > voltage_limit[i]
            if restart[i]:
                if draw_starts:  # the autoreset of a plain sub-env: the next of its start tilts
                    x[i] = xd[i] = thd[i] = 0.0
                    th[i] = start_tilts[i, next_start[i]]
                    next_start[i] += 1
                    k[i] = 0
                ki = k[i]
                e = table[ri, 0, ki] - x[i]
            else:
                d = delay[i]
                if d > 0:  # the actuator's FIFO: the voltage commanded d steps ago
                    held = fifo[i, 0]
                    for m in range(fifo.shape[1] - 1):
                        fifo[i, m] = fifo[i, m + 1]
                    fifo[i, d - 1] = v
                    v = held
                c = PlantConstants(beta[i], ml[i], j[i], a[i], ke[i], r[i], g[i], coupling[i])
                x[i], xd[i], th[i], thd[i] = dyn.advance(x[i], xd[i], th[i], thd[i], v, force[i], moment[i],
                                                         c, dt, substeps)
                ki = k[i] + 1
                k[i] = ki
                e = table[ri, 0, ki] - x[i]
                f, lo, b, rw = judge(x[i], xd[i], th[i], thd[i], e, act, tilt_limit, error_limit, w)
            volt[i] = v
            obs[i, 0] = x[i]
            obs[i, 1] = xd[i]
            obs[i, 2] = th[i]
            obs[i, 3] = thd[i]
            obs[i, 4] = table[ri, 0, ki]
            obs[i, 5] = table[ri, 1, ki]
            obs[i, 6] = table[ri, 2, ki]
            rew[i] = rw
            fallen[i] = f
            lost[i] = lo
            blown[i] = b
            term[i] = f or lo or b
            trunc[i] = ki >= max_steps and not restart[i]
            error[i] = e
            t[i] = ki * dt

    return jit.njit(error_model="numpy", parallel=parallel)(step)


class Amplifier(NamedTuple):
    """What stands between an action and the motor terminals, per sub-env: ``max_voltage`` [V]
    (action 1), the actuator's ``voltage_limit`` [V] and ``dead_zone`` [V] (``(n,)``), its
    ``delay`` in steps (``(n,)`` int) and the FIFO of commanded voltages ``fifo`` (``(n, D)``,
    ``D`` at least the largest delay; updated in place)."""

    max_voltage: float
    voltage_limit: np.ndarray
    dead_zone: np.ndarray
    delay: np.ndarray
    fifo: np.ndarray


class StartTilts(NamedTuple):
    """Start tilts drawn ahead for autoresets: sub-env ``i`` restarts at rest at tilt
    ``tilts[i, next[i]]`` (``next`` advanced in place; the caller keeps ``next[i] < tilts.shape[1]``
    for every sub-env that restarts)."""

    tilts: np.ndarray
    next: np.ndarray


class StepResult(NamedTuple):
    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    fallen: np.ndarray
    lost: np.ndarray
    blown: np.ndarray
    error: np.ndarray
    voltage: np.ndarray
    saturated: np.ndarray
    t: np.ndarray


def delay_line(voltage: np.ndarray, live: np.ndarray, delay: np.ndarray, fifo: np.ndarray) -> np.ndarray:
    """The voltages the actuator applies: for each ``live`` sub-env with ``delay > 0`` the one
    commanded ``delay`` steps ago, from its FIFO (``fifo`` updated in place); the others pass straight through."""
    out = voltage.copy()
    rows = np.flatnonzero((delay > 0) & live)
    out[rows] = fifo[rows, 0]
    fifo[rows, :-1] = fifo[rows, 1:]
    fifo[rows, delay[rows] - 1] = voltage[rows]
    return out


def step_batch(state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], action: np.ndarray,
               amplifier: Amplifier, force: np.ndarray, moment: np.ndarray, c: PlantConstants, k: np.ndarray,
               restart: np.ndarray, table: np.ndarray, rows: np.ndarray, config: Any, max_steps: int,
               starts: StartTilts | None = None, parallel: bool | None = None,
               compiled: bool | None = None) -> StepResult:
    """One control period of the vector env's task for every sub-env not in ``restart``.

    ``action`` (``(n,)``, unclipped) goes through the ``amplifier`` (clip to [-1, 1], then
    :attr:`twsbr_gym.task.StepRule.command` and the delay); ``state`` (four float arrays) and the
    step counters ``k`` are updated in place. The sub-envs in ``restart`` do not step: with
    ``starts`` they restart at rest at their next start tilt (``k = 0``; a plain autoreset),
    without it they have been reset already; either way they report their first observation,
    reward 0 and no termination. ``table`` holds references ``(R, 3, K)`` at steps ``0..K-1``
    (covering ``k + 1``); sub-env ``i`` follows row ``rows[i]`` (one row for a fixed reference,
    one per sub-env for a random one). Returns the noise-free observation, reward,
    ``terminated``, ``truncated``, the three outcome flags, the true tracking error [m], the
    voltage applied [V], whether the action saturated (beyond [-1, 1] or the actuator's limit)
    and the time [s]. The compiled loop and the numpy path compute the same formulas (tested
    equal to 1e-12); ``parallel`` (default: at least :data:`PARALLEL_MIN_ENVS` sub-envs) runs the
    compiled loop on numba's threads; ``compiled`` (default :func:`use_numba`) chooses the path."""
    x, x_dot, theta, theta_dot = state
    n = x.shape[0]
    w = config.weights
    amp = amplifier
    if not (use_numba() if compiled is None else compiled):
        if starts is not None and restart.any():
            idx = np.flatnonzero(restart)
            x[idx] = x_dot[idx] = theta_dot[idx] = 0.0
            theta[idx] = starts.tilts[idx, starts.next[idx]]
            starts.next[idx] += 1
            k[idx] = 0
        live = ~restart
        a, voltage = BATCHED_RULE.command(action, amp.max_voltage, amp.voltage_limit, amp.dead_zone)
        saturated = (np.abs(action) > 1.0) | (np.abs(a * amp.max_voltage) > amp.voltage_limit)
        voltage = delay_line(voltage, live, amp.delay, amp.fifo)
        new = BATCHED.advance(x, x_dot, theta, theta_dot, voltage, force, moment, c, config.dt, config.substeps)
        for old, value in zip(state, new, strict=True):
            np.copyto(old, value, where=live)
        k += live
        ref = table[0][:, k] if table.shape[0] == 1 else table[rows, :, k].T
        error = ref[0] - x
        *flags, rew = BATCHED_RULE.judge(x, x_dot, theta, theta_dot, error, a, config.tilt_limit,
                                         config.error_limit, w)
        fallen, lost, blown = (flag & live for flag in flags)
        rew = np.where(restart, 0.0, rew)
        obs = np.stack([x, x_dot, theta, theta_dot, ref[0], ref[1], ref[2]], axis=1)
        return StepResult(obs, rew, fallen | lost | blown, live & (k >= max_steps), fallen, lost, blown, error,
                          voltage, saturated, k * config.dt)
    parallel = n >= PARALLEL_MIN_ENVS if parallel is None else parallel
    kernel = compiled_step(parallel)
    reward, error, voltage, t = np.empty((4, n))  # rows of one block each: views, one allocation
    terminated, truncated, fallen, lost, blown, saturated = np.empty((6, n), dtype=bool)
    out = StepResult(np.empty((n, 7)), reward, terminated, truncated, fallen, lost, blown, error, voltage, saturated, t)
    tilts, nxt = starts if starts is not None else _NO_STARTS
    args = (x, x_dot, theta, theta_dot, action, float(amp.max_voltage), amp.voltage_limit, amp.dead_zone, amp.delay,
            amp.fifo, force, moment, *c, k, restart, starts is not None, tilts, nxt, table, rows, float(config.dt),
            int(config.substeps), float(config.tilt_limit), float(config.error_limit),
            Weights.of(w), int(max_steps), *out)
    if parallel:
        with PARALLEL_LOCK:
            jit.call(kernel, "vector-env step", *args)
    else:
        jit.call(kernel, "vector-env step", *args)
    return out


_NO_STARTS = StartTilts(np.zeros((1, 1)), np.zeros(1, dtype=np.int64))
