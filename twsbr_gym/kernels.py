"""Optional fused kernels: the very same formulas compiled with numba.

:func:`step_batch` is the vector env's whole step (the dynamics of
:func:`twsbr_gym.dynamics.make_dynamics` on ``math.sin``/``math.cos``, the reference, termination,
reward and observation) in one compiled loop over sub-envs, on numba's threads for large batches;
without numba, or with ``TWSBR_NUMBA=0``, it takes the numpy path
(:data:`twsbr_gym.dynamics.BATCHED`). :func:`fused_episodes` runs whole episodes of a control law.
Every compiled path is tested equal to 1e-12 against the numpy and scalar paths.
"""

from __future__ import annotations

import math
import os
import threading
from typing import Any, NamedTuple

import numpy as np

from twsbr_gym.dynamics import BATCHED, make_dynamics
from twsbr_gym.params import PlantConstants
from twsbr_gym.task import outcome, reward

__all__ = ["step_batch", "fused_episodes", "fused_supported", "numba_available", "use_numba"]


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def use_numba() -> bool:
    """Whether the kernels take the compiled path (numba installed and ``TWSBR_NUMBA`` != 0)."""
    return os.environ.get("TWSBR_NUMBA", "1") != "0" and numba_available()


# ----------------------------------------------------------------------------- one vector-env step
_step: dict[bool, Any] = {}
_parallel_lock = threading.Lock()  # numba's default (workqueue) threading layer is not thread-safe
PARALLEL_MIN_ENVS = 512
"""Batches of at least this many sub-envs are stepped on all of numba's threads (``prange``): each
sub-env is computed alone, so the result is the same on any number of threads."""


class _Weights(NamedTuple):  # RewardWeights as numba sees it (same field names)
    tilt_scale: float
    action_weight: float
    tracking_weight: float
    tracking_scale: float


def _build_step(parallel: bool):
    import numba

    jit = numba.njit(cache=True, error_model="numpy")
    prange = numba.prange
    dyn = make_dynamics(math.sin, math.cos, jit=jit)
    finished = jit(outcome)
    score = numba.njit(cache=False, error_model="numpy")(reward)  # takes the builtin min: not cacheable alone

    def step(x, xd, th, thd, act, volt, force, moment, beta, ml, j, a, ke, r, g, coupling, k, restart, table,
             dt, substeps, tilt_limit, error_limit, w, max_steps, obs, rew, term, trunc, fallen, lost, blown, error):
        for i in prange(x.shape[0]):
            f = lo = b = False
            rw = 0.0
            if restart[i]:
                ki = k[i]
                e = table[0, ki] - x[i]
            else:
                c = PlantConstants(beta[i], ml[i], j[i], a[i], ke[i], r[i], g[i], coupling[i])
                x[i], xd[i], th[i], thd[i] = dyn.advance(x[i], xd[i], th[i], thd[i], volt[i], force[i], moment[i],
                                                         c, dt, substeps)
                ki = k[i] + 1
                k[i] = ki
                e = table[0, ki] - x[i]
                f, lo, b = finished(x[i], xd[i], th[i], thd[i], e, tilt_limit, error_limit)
                if not b:
                    rw = score(th[i], act[i], e, w, min)
            obs[i, 0] = x[i]
            obs[i, 1] = xd[i]
            obs[i, 2] = th[i]
            obs[i, 3] = thd[i]
            obs[i, 4] = table[0, ki]
            obs[i, 5] = table[1, ki]
            obs[i, 6] = table[2, ki]
            rew[i] = rw
            fallen[i] = f
            lost[i] = lo
            blown[i] = b
            term[i] = f or lo or b
            trunc[i] = ki >= max_steps and not restart[i]
            error[i] = e

    return numba.njit(cache=True, error_model="numpy", parallel=parallel)(step)


class StepResult(NamedTuple):
    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    fallen: np.ndarray
    lost: np.ndarray
    blown: np.ndarray
    error: np.ndarray


def step_batch(state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], action: np.ndarray,
               voltage: np.ndarray, force: np.ndarray, moment: np.ndarray, c: PlantConstants, k: np.ndarray,
               restart: np.ndarray, table: np.ndarray, config: Any, max_steps: int,
               parallel: bool | None = None) -> StepResult:
    """One control period of the vector env's task for every sub-env not in ``restart``.

    ``state`` (four float arrays) and the step counters ``k`` are updated in place; the sub-envs in
    ``restart`` (already reset) keep their state and report their first observation, reward 0
    and no termination. ``table`` holds the reference ``(3, K)`` at steps ``0..K-1`` and must
    cover ``k + 1``. Returns the noise-free observation, reward, ``terminated``, ``truncated``,
    the three outcome flags and the true tracking error [m]. The compiled loop and the numpy path
    compute the same formulas (tested equal to 1e-12); ``parallel`` (default: at least
    :data:`PARALLEL_MIN_ENVS` sub-envs) runs the compiled loop on numba's threads."""
    x, x_dot, theta, theta_dot = state
    n = x.shape[0]
    w = config.weights
    if not use_numba():
        live = ~restart
        new = BATCHED.advance(x, x_dot, theta, theta_dot, voltage, force, moment, c, config.dt, config.substeps)
        for old, value in zip(state, new, strict=True):
            np.copyto(old, value, where=live)
        k += live
        ref = table[:, k]
        error = ref[0] - x
        fallen, lost, blown = (flag & live for flag in outcome(x, x_dot, theta, theta_dot, error,
                                                                 config.tilt_limit, config.error_limit))
        rew = np.where(blown | restart, 0.0, reward(theta, action, error, w, np.minimum))
        obs = np.stack([x, x_dot, theta, theta_dot, ref[0], ref[1], ref[2]], axis=1)
        return StepResult(obs, rew, fallen | lost | blown, live & (k >= max_steps), fallen, lost, blown, error)
    parallel = n >= PARALLEL_MIN_ENVS if parallel is None else parallel
    if parallel not in _step:
        _step[parallel] = _build_step(parallel)
    out = StepResult(np.empty((n, 7)), np.empty(n), *(np.empty(n, dtype=bool) for _ in range(5)), np.empty(n))
    args = (x, x_dot, theta, theta_dot, action, voltage, force, moment, *c, k, restart, table, float(config.dt),
            int(config.substeps), float(config.tilt_limit), float(config.error_limit),
            _Weights(w.tilt_scale, w.action_weight, w.tracking_weight, w.tracking_scale), int(max_steps), *out)
    if parallel:
        with _parallel_lock:
            _step[parallel](*args)
    else:
        _step[parallel](*args)
    return out


# ----------------------------------------------------------------------------- fused episodes
_fused: dict[tuple[Any, str], Any] = {}


def _build_fused(law_factory: Any, law_name: str):
    import numba

    jit = numba.njit(cache=False, error_model="numpy")
    dyn = make_dynamics(math.sin, math.cos, jit=jit)
    law = getattr(law_factory(dyn.accel, jit=jit), law_name)
    finished = jit(outcome)

    @jit
    def run(x0, xd0, th0, thd0, beta, ml, j, a, ke, r, g, coupling, params, ref, force, moment, limit, vmax, dt,
            substeps, tilt_limit, error_limit, out_ise, out_steps):
        horizon = ref.shape[0] - 1
        for i in range(x0.shape[0]):
            c = PlantConstants(beta[i], ml[i], j[i], a[i], ke[i], r[i], g[i], coupling[i])
            x, xd, th, thd = x0[i], xd0[i], th0[i], thd0[i]
            p = params[i]
            ise = 0.0
            taken = horizon
            for k in range(horizon):
                e = ref[k, 0] - x
                ise += e * e
                act = law(x, xd, th, thd, ref[k, 0], ref[k, 1], ref[k, 2], p) / vmax
                if not (act - act == 0.0):  # NaN or inf: the objective applies 0
                    act = 0.0
                act = min(1.0, max(-1.0, act))
                v = min(limit[i], max(-limit[i], act * vmax))
                x, xd, th, thd = dyn.advance(x, xd, th, thd, v, force[k, i], moment[k, i], c, dt, substeps)
                fallen, lost, blown = finished(x, xd, th, thd, ref[k + 1, 0] - x, tilt_limit, error_limit)
                if fallen or lost or blown:
                    taken = k + 1
                    break
            out_ise[i] = ise * dt
            out_steps[i] = taken

    return run


def fused_supported(env: Any) -> bool:
    """Whether :func:`fused_episodes` can run this env's episodes (no noise, dead-zone or delay)."""
    return use_numba() and not env._noisy.any() and not env._dead_zone.any() and not env._delay.any()


def fused_episodes(law_factory: Any, law_name: str, params: np.ndarray, env: Any, horizon: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Whole episodes of a batched control law on a freshly reset vector env in one compiled call.

    The law (from ``law_factory(accel, jit)``, e.g. :func:`controllers.laws.make_laws`) and the
    plant are the same formulas as the step-by-step path; the forces and the reference come from
    the env's own functions, tabulated over the horizon. Returns ``(ISE [m^2 s], steps taken)``."""
    key = (law_factory, law_name)
    if key not in _fused:
        _fused[key] = _build_fused(law_factory, law_name)
    from twsbr_gym.uncertainty import force_terms

    n = env.num_envs
    ks = np.arange(horizon + 1)
    ref = np.ascontiguousarray(np.stack(env.config.reference(ks * env.dt), axis=1))
    force = np.zeros((horizon, n))
    moment = np.zeros((horizon, n))
    if env._terms.shape[1]:
        for k in range(horizon):
            force[k], moment[k] = force_terms(np.full(n, k * env.dt), env._terms, env._heights)
    out_ise = np.empty(n)
    out_steps = np.empty(n, dtype=np.int64)
    cfg = env.config
    _fused[key](env._x.copy(), env._x_dot.copy(), env._theta.copy(), env._theta_dot.copy(),
                *(np.ascontiguousarray(v, dtype=float) for v in env.plant), np.ascontiguousarray(params, dtype=float),
                ref, force, moment, np.ascontiguousarray(env._limit), float(cfg.max_voltage), float(cfg.dt),
                int(cfg.substeps), float(cfg.tilt_limit), float(cfg.error_limit), out_ise, out_steps)
    return out_ise, out_steps
