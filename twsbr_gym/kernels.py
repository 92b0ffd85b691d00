"""The compiled loops: the vector env's step and the fused episode loop, both made of [`twsbr_gym.step`][twsbr_gym.step]
(whose compiled copy, `compiled_step`, also gives the single env its one call a period).

`step_batch` is the vector env's whole step for every sub-env: the control period of
[`twsbr_gym.step`][twsbr_gym.step] (amplifier, delay, dynamics, outcome and reward), the reference, the
observation with its sensor noise, the info arrays and a plain sub-env's autoreset. It runs in
one compiled loop over sub-envs (numba's threads from `PARALLEL_MIN_ENVS` on) or, without
numba or with ``TWSBR_NUMBA=0``, on numpy ([`twsbr_gym.step.BATCHED_STEP`][twsbr_gym.step.BATCHED_STEP]); the two are
tested equal to 1e-12.

`run_episodes` runs whole tabulated episodes ([`twsbr_gym.episodes.EpisodeBatch`][twsbr_gym.episodes.EpisodeBatch])
under a control law handed in by the caller (a compiled function of the seven observation values
and a parameter row, returning the voltage [V]) and returns each episode's ISE and the steps it
took: the tuners' fast path, equal to stepping the env with that law.
"""

from __future__ import annotations

import functools
import math
import os
import threading
from typing import Any, NamedTuple

import numpy as np

from twsbr_gym import jit
from twsbr_gym.dynamics import Dynamics, make_dynamics
from twsbr_gym.params import PlantConstants
from twsbr_gym.step import BATCHED_STEP, HIGH, Amplifier, Step, Task, choose, make_step

__all__ = [
    "step_batch",
    "StepState",
    "StepResult",
    "Disturbance",
    "Restart",
    "Reference",
    "run_episodes",
    "compiled_step",
    "compiled_vector_step",
    "compiled_dynamics",
    "numba_available",
    "use_numba",
    "PARALLEL_MIN_ENVS",
]


@functools.cache
def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def use_numba() -> bool:
    """Whether the kernels take the compiled path: numba installed, ``TWSBR_NUMBA`` != 0 and
    numba's own ``NUMBA_DISABLE_JIT`` unset (with it numba hands back plain Python functions,
    which the numpy path runs far faster than the compiled loops would run uncompiled)."""
    disabled = os.environ.get("NUMBA_DISABLE_JIT", "0").strip() not in ("", "0")
    return os.environ.get("TWSBR_NUMBA", "1") != "0" and not disabled and numba_available()


def compiled_dynamics() -> Dynamics:
    """[`twsbr_gym.dynamics.make_dynamics`][twsbr_gym.dynamics.make_dynamics] on ``math.sin``/``math.cos``, compiled by numba
    (cached on disk, [`twsbr_gym.jit`][twsbr_gym.jit])."""
    return make_dynamics(math.sin, math.cos, jit=jit.njit(error_model="numpy"))


@functools.cache
def compiled_step() -> Step:
    """[`twsbr_gym.step.make_step`][twsbr_gym.step.make_step] on floats, compiled by numba (cached on disk)."""
    return make_step(math.sin, math.cos, choose, min, max, jit=jit.njit(error_model="numpy"))


class StepState(NamedTuple):
    """The dynamic state of ``n`` sub-envs, updated in place: ``values`` ``(4, n)`` (rows ``x,
    x_dot, theta, theta_dot``), ``counters`` ``(2, n)`` (the step ``k`` and the next slot ``head``
    of each row of the actuator's ring ``fifo`` ``(n, D)``). Blocks, not one array per quantity:
    inside a parallel compiled loop, writes into a record's 1-D arrays are lost."""

    values: np.ndarray
    counters: np.ndarray
    fifo: np.ndarray

    @classmethod
    def zeros(cls, n: int, ring: int = 1) -> StepState:
        return cls(np.zeros((4, n)), np.zeros((2, n), dtype=np.int64), np.zeros((n, ring)))

    x = property(lambda self: self.values[0])
    x_dot = property(lambda self: self.values[1])
    theta = property(lambda self: self.values[2])
    theta_dot = property(lambda self: self.values[3])
    k = property(lambda self: self.counters[0])
    head = property(lambda self: self.counters[1])


class Disturbance(NamedTuple):
    """This step's generalised forces ``force`` [N] and ``moment`` [N m] ``(n,)``, and the sensor
    ``noise`` ``(n, 7)`` of the sub-envs with ``noisy``."""

    force: np.ndarray
    moment: np.ndarray
    noise: np.ndarray
    noisy: np.ndarray


class Restart(NamedTuple):
    """The sub-envs in ``mask`` do not step: with ``draw`` they restart first at rest at their next
    start tilt (``tilts`` ``(n, B)``, ``next`` ``(1, n)``, advanced in place: a plain autoreset),
    else they have been reset already."""

    mask: np.ndarray
    draw: bool
    tilts: np.ndarray
    next: np.ndarray


NO_RESTART_TILTS = (np.zeros((1, 1)), np.zeros((1, 1), dtype=np.int64))


class Reference(NamedTuple):
    """References ``table`` ``(R, 3, K)`` at steps ``0..K-1``; sub-env ``i`` follows ``rows[i]``."""

    table: np.ndarray
    rows: np.ndarray


class StepResult(NamedTuple):
    """What a step returns, in blocks (see `StepState`): ``obs`` ``(n, 7)``, ``values``
    ``(4, n)`` (reward, error [m], voltage [V], t [s]) and ``flags`` ``(6, n)`` (terminated,
    truncated, fallen, lost, blown up, saturated)."""

    obs: np.ndarray
    values: np.ndarray
    flags: np.ndarray

    @classmethod
    def empty(cls, n: int) -> StepResult:
        return cls(np.empty((n, 7)), np.empty((4, n)), np.empty((6, n), dtype=bool))

    reward = property(lambda self: self.values[0])
    error = property(lambda self: self.values[1])
    voltage = property(lambda self: self.values[2])
    t = property(lambda self: self.values[3])
    terminated = property(lambda self: self.flags[0])
    truncated = property(lambda self: self.flags[1])
    fallen = property(lambda self: self.flags[2])
    lost = property(lambda self: self.flags[3])
    blown = property(lambda self: self.flags[4])
    saturated = property(lambda self: self.flags[5])


PARALLEL_LOCK = threading.Lock()
"""Held around every parallel compiled call: numba's default (workqueue) threading layer is not thread-safe."""
PARALLEL_MIN_ENVS = 512
"""Batches of at least this many sub-envs are stepped on all of numba's threads (``prange``): each
sub-env is computed alone, so the result is the same on any number of threads."""


def _plant_row(p: PlantConstants, i: Any) -> PlantConstants:
    return PlantConstants(p.beta[i], p.mL[i], p.J[i], p.a[i], p.Ke[i], p.r[i], p.g[i], p.coupling[i])


def _build_step(parallel: bool) -> Any:
    """The compiled vector-env step: one loop over sub-envs of `compiled_step`'s pieces."""
    import numba

    prange = numba.prange
    s = compiled_step()
    actuate, control, read, settle, restart_row = s.actuate, s.control, s.read, s.settle, s.restart
    plant_row = jit.njit(error_model="numpy")(_plant_row)

    def step(st, plant, amp, action, dist, restart, ref, task, out):
        # records' fields as locals first (a parallel loop takes no nested record)
        state, counters, fifo = st
        limit, dead_zone, offset, delay = amp
        force, moment, noise, noisy = dist
        table, rows = ref
        obs, values, flags = out
        mask, draw, tilts, nxt = restart
        for i in prange(action.shape[0]):
            a, v, flags[5, i] = actuate(action[i], (limit[i], dead_zone[i], offset[i]), task.max_voltage)
            f = lo = b = False
            rw = 0.0
            ri = rows[i]
            if mask[i] and draw:  # the autoreset of a plain sub-env: the next of its start tilts
                restart_row(i, state, counters, (tilts, nxt))
            k = counters[0, i]
            if not mask[i]:  # a restarting sub-env reports its first observation
                k += 1
                state[0, i], state[1, i], state[2, i], state[3, i], counters[1, i], v, _, f, lo, b, rw = control(
                    (state[0, i], state[1, i], state[2, i], state[3, i]),
                    a,
                    v,
                    (fifo, i, counters[1, i]),
                    delay[i],
                    plant_row(plant, i),
                    (force[i], moment[i]),
                    table[ri, 0, k],
                    task,
                )
                counters[0, i] = k
            for j in range(4):
                obs[i, j] = state[j, i]
            for j in range(3):
                obs[i, 4 + j] = table[ri, j, k]
            if noisy[i]:
                for j in range(7):
                    obs[i, j] = read(obs[i, j], noise[i, j], HIGH[j])
            if b:
                for j in range(7):
                    obs[i, j] = settle(obs[i, j], HIGH[j])
            values[0, i], values[1, i], values[2, i], values[3, i] = rw, table[ri, 0, k] - state[0, i], v, k * task.dt
            flags[0, i], flags[1, i] = f or lo or b, k >= task.max_steps and not mask[i]
            flags[2, i], flags[3, i], flags[4, i] = f, lo, b

    return jit.njit(error_model="numpy", parallel=parallel)(step)


_step: dict[bool, Any] = {}


def compiled_vector_step(parallel: bool) -> Any:
    """The compiled step loop (the numba dispatcher; on numba's threads if ``parallel``), built
    once per process and loaded from the disk cache where it is ([`twsbr_gym.jit`][twsbr_gym.jit])."""
    if parallel not in _step:
        _step[parallel] = _build_step(parallel)
    return _step[parallel]


def _numpy_step(
    st: StepState,
    plant: PlantConstants,
    amp: Amplifier,
    action: np.ndarray,
    dist: Disturbance,
    restarting: Restart,
    ref: Reference,
    task: Task,
    out: StepResult,
) -> None:
    """The same step on numpy: the pieces of `BATCHED_STEP` on the rows that step."""
    s = BATCHED_STEP
    table, rows = ref
    restart = restarting.mask
    if restarting.draw and restart.any():
        s.restart(np.flatnonzero(restart), st.values, st.counters, restarting[2:])
    a, v, out.saturated[:] = s.actuate(action, amp[:3], task.max_voltage)
    live = np.flatnonzero(~restart)
    k = st.k + ~restart
    x_ref = table[rows, 0, k]
    out.flags[2:5] = False
    out.reward[:] = 0.0
    if live.size:
        *new, st.head[live], v[live], _, f, lo, b, rw = s.control(
            tuple(st.values[:, live]),
            a[live],
            v[live],
            (st.fifo, live, st.head[live]),
            amp.delay[live],
            _plant_row(plant, live),
            (dist.force[live], dist.moment[live]),
            x_ref[live],
            task,
        )
        st.values[:, live] = new
        out.fallen[live], out.lost[live], out.blown[live], out.reward[live] = f, lo, b, rw
    st.k[:] = k
    out.obs[:] = np.concatenate([st.values, table[rows, :, k].T]).T
    noisy = np.flatnonzero(dist.noisy)
    out.obs[noisy] = s.read(out.obs[noisy], dist.noise[noisy], HIGH)
    out.obs[out.blown] = s.settle(out.obs[out.blown], HIGH)
    out.voltage[:], out.error[:], out.t[:] = v, x_ref - st.x, k * task.dt
    out.terminated[:] = out.fallen | out.lost | out.blown
    out.truncated[:] = (k >= task.max_steps) & ~restart


def step_batch(
    st: StepState,
    plant: PlantConstants,
    amp: Amplifier,
    action: np.ndarray,
    dist: Disturbance,
    restart: Restart,
    ref: Reference,
    task: Task,
    parallel: bool | None = None,
    compiled: bool | None = None,
) -> StepResult:
    """One control period of the vector env's task for every sub-env not in ``restart.mask``.

    ``action`` (``(n,)``, unclipped) goes through the amplifier ``amp`` and the actuator's ring;
    ``st`` is updated in place. The sub-envs in ``restart.mask`` do not step (a plain autoreset
    restarts them first); they report their first observation, reward 0 and no termination.
    Returns the observation (with the sensor noise of ``dist`` on the noisy sub-envs), reward,
    ``terminated``, ``truncated``, the three outcome flags, the true tracking error [m], the
    voltage applied [V], whether the action saturated and the time [s]. ``parallel`` (default: at
    least `PARALLEL_MIN_ENVS` sub-envs) runs the compiled loop on numba's threads;
    ``compiled`` (default `use_numba`) chooses the path."""
    n = action.shape[0]
    out = StepResult.empty(n)
    if not (use_numba() if compiled is None else compiled):
        _numpy_step(st, plant, amp, action, dist, restart, ref, task, out)
        return out
    parallel = n >= PARALLEL_MIN_ENVS if parallel is None else parallel
    kernel = compiled_vector_step(parallel)
    if parallel:
        with PARALLEL_LOCK:
            jit.call(kernel, "vector-env step", st, plant, amp, action, dist, restart, ref, task, out)
    else:
        jit.call(kernel, "vector-env step", st, plant, amp, action, dist, restart, ref, task, out)
    return out


# ----------------------------------------------------------------------------- the fused episode loop
_fused: dict[Any, Any] = {}


def _build_fused(law: Any) -> Any:
    """Whole episodes under ``law`` in one compiled loop over episodes (numba's threads; each
    episode alone, so the numbers do not depend on the thread count)."""
    import numba

    prange = numba.prange
    s = compiled_step()
    actuate, control, read = s.actuate, s.control, s.read
    plant_row = jit.njit(error_model="numpy")(_plant_row)

    def run(tables, task, plant, amp, params, out_ise, out_steps):
        state, first_obs, ref, force, moment, noise, noise_row = tables
        limit, dead_zone, offset, delay = amp
        horizon = ref.shape[0] - 1
        m = state.shape[1]
        for i in prange(params.shape[0]):
            ep = i % m  # row i of the parameters runs episode i % m (candidate-major)
            c = plant_row(plant, ep)
            x, xd, th, thd = state[0, ep], state[1, ep], state[2, ep], state[3, ep]
            o = first_obs[ep].copy()
            p = params[i]
            row = noise_row[ep]
            fifo = np.zeros((1, max(1, delay[ep])))
            head = 0
            ise = 0.0
            taken = horizon
            for k in range(horizon):
                e = ref[k, 0] - x
                ise += e * e
                act = law(o[0], o[1], o[2], o[3], o[4], o[5], o[6], p) / task.max_voltage
                if not (act - act == 0.0):  # NaN or inf: the objective applies 0
                    act = 0.0
                a, v, _ = actuate(act, (limit[ep], dead_zone[ep], offset[ep]), task.max_voltage)
                x, xd, th, thd, head, v, _, fallen, lost, blown, _ = control(
                    (x, xd, th, thd), a, v, (fifo, 0, head), delay[ep], c, (force[k, ep], moment[k, ep]), ref[k + 1, 0], task
                )
                if fallen or lost or blown:
                    taken = k + 1
                    break
                o[0], o[1], o[2], o[3], o[4], o[5], o[6] = x, xd, th, thd, ref[k + 1, 0], ref[k + 1, 1], ref[k + 1, 2]
                if row >= 0:  # the noisy reading, clipped into the observation space as the env clips it
                    for j in range(7):
                        o[j] = read(o[j], noise[k, row, j], HIGH[j])
            out_ise[i] = ise * task.dt
            out_steps[i] = taken

    return jit.njit(error_model="numpy", parallel=True, nogil=True)(run)


def run_episodes(law: Any, params: np.ndarray, batch: Any, label: str = "episode") -> tuple[np.ndarray, np.ndarray]:
    """``(ISE [m^2 s], steps taken)`` per row of ``params`` on the episodes of ``batch`` (an
    [`twsbr_gym.episodes.EpisodeBatch`][twsbr_gym.episodes.EpisodeBatch]) under ``law``: a numba-compiled function
    ``law(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p) -> voltage [V]`` with one
    parameter row ``params[i]`` per run: row ``i`` runs episode ``i % m`` of the ``m`` in the batch
    (a population of candidates on common episodes, candidate-major). A non-finite voltage
    applies 0 V; a law that raises in any run is a ``RuntimeError`` (or its own exception)."""
    if law not in _fused:
        _fused[law] = _build_fused(law)
    n = params.shape[0]
    if n % batch.num_envs:
        raise ValueError(f"{n} parameter rows do not tile the batch's {batch.num_envs} episodes")
    out_ise = np.full(n, np.nan)
    out_steps = np.full(n, -1, dtype=np.int64)  # a row a failing law never finished stays so
    with PARALLEL_LOCK:  # numba's default threading layer is not thread-safe
        tables = (
            batch.state,
            batch.first_observation,
            batch.reference,
            batch.force,
            batch.force_moment,
            batch.noise,
            batch.noise_row,
        )  # a parallel loop takes flat records only
        jit.call(
            _fused[law],
            f"{label} episode",
            tables,
            batch.task,
            batch.episodes.plant,
            batch.episodes.amplifier,
            np.ascontiguousarray(params, dtype=float),
            out_ise,
            out_steps,
        )
    unfinished = int(np.count_nonzero(out_steps < 0))
    if unfinished:  # numba's parallel loop drops an exception raised in some of its rows, not all
        raise RuntimeError(f"the law failed in {unfinished} of {n} runs of the parallel loop")
    return out_ise, out_steps
