"""The objective's fast path: whole episodes of a batched control law in one compiled call.

The vector env tabulates the coming episodes (:meth:`TWSBRVectorEnv.start_episodes`: start
states, true plants, reference, forces, amplifier, delays and sensor noise); this kernel runs
them with the same pieces the env steps with (the compiled dynamics and step rule of
:mod:`twsbr_gym.kernels`) and the laws of :func:`controllers.laws.make_laws`, and returns each
episode's ISE and the steps it took. It equals the step-by-step path of the objective to 1e-12
(tested per uncertainty model); without numba the objective takes that path. The episodes run on
numba's threads (each alone, so the numbers do not depend on the thread count).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.laws import compiled_laws
from twsbr_gym import jit, kernels
from twsbr_gym.params import PlantConstants
from twsbr_gym.task import OBS_HIGH
from twsbr_gym.vector_env import EpisodeBatch

__all__ = ["run_episodes", "available"]

_kernels: dict[str, Any] = {}


def available() -> bool:
    """Whether the compiled path is on (numba installed and ``TWSBR_NUMBA`` != 0)."""
    return kernels.use_numba()


def _build(law_name: str):
    import numba

    dyn = kernels.compiled_dynamics()
    rule = kernels.compiled_rule()
    command, judge = rule.command, rule.judge
    law = getattr(compiled_laws(), law_name)
    prange = numba.prange
    h0, h1, h2, h3, h4, h5, h6 = (float(v) for v in OBS_HIGH)

    def run(state, beta, ml, j, a, ke, r, g, coupling, first_obs, ref, force, moment, limit, dead_zone, delay, noise,
            noise_row, params, vmax, dt, substeps, tilt_limit, error_limit, weights, out_ise, out_steps):
        horizon = ref.shape[0] - 1
        for i in prange(state.shape[1]):  # each episode alone: the same numbers on any number of threads
            c = PlantConstants(beta[i], ml[i], j[i], a[i], ke[i], r[i], g[i], coupling[i])
            x, xd, th, thd = state[0, i], state[1, i], state[2, i], state[3, i]
            o0, o1, o2, o3, o4, o5, o6 = (first_obs[i, 0], first_obs[i, 1], first_obs[i, 2], first_obs[i, 3],
                                          first_obs[i, 4], first_obs[i, 5], first_obs[i, 6])
            p = params[i]
            row = noise_row[i]
            d = delay[i]
            buffer = np.zeros(max(1, d))
            head = 0
            ise = 0.0
            taken = horizon
            for k in range(horizon):
                e = ref[k, 0] - x
                ise += e * e
                act = law(o0, o1, o2, o3, o4, o5, o6, p) / vmax
                if not (act - act == 0.0):  # NaN or inf: the objective applies 0
                    act = 0.0
                act, v = command(act, vmax, limit[i], dead_zone[i])
                if d > 0:  # a FIFO of d voltages
                    v, buffer[head] = buffer[head], v
                    head = (head + 1) % d
                x, xd, th, thd = dyn.advance(x, xd, th, thd, v, force[k, i], moment[k, i], c, dt, substeps)
                fallen, lost, blown, _ = judge(x, xd, th, thd, ref[k + 1, 0] - x, act, tilt_limit, error_limit,
                                               weights)
                if fallen or lost or blown:
                    taken = k + 1
                    break
                o0, o1, o2, o3 = x, xd, th, thd
                o4, o5, o6 = ref[k + 1, 0], ref[k + 1, 1], ref[k + 1, 2]
                if row >= 0:  # the noisy reading, clipped into the observation space as the env clips it
                    o0 = min(max(o0 + noise[k, row, 0], -h0), h0)
                    o1 = min(max(o1 + noise[k, row, 1], -h1), h1)
                    o2 = min(max(o2 + noise[k, row, 2], -h2), h2)
                    o3 = min(max(o3 + noise[k, row, 3], -h3), h3)
                    o4 = min(max(o4 + noise[k, row, 4], -h4), h4)
                    o5 = min(max(o5 + noise[k, row, 5], -h5), h5)
                    o6 = min(max(o6 + noise[k, row, 6], -h6), h6)
            out_ise[i] = ise * dt
            out_steps[i] = taken

    return jit.njit(error_model="numpy", parallel=True, nogil=True)(run)


def run_episodes(law_name: str, params: np.ndarray, batch: EpisodeBatch) -> tuple[np.ndarray, np.ndarray]:
    """``(ISE [m^2 s], steps taken)`` per sub-env of ``batch`` under the law ``law_name`` with
    one parameter row per sub-env (``params`` of shape ``(n, d')``, as ``Policy.law_params``)."""
    if law_name not in _kernels:
        _kernels[law_name] = _build(law_name)
    n = batch.num_envs
    out_ise = np.empty(n)
    out_steps = np.empty(n, dtype=np.int64)
    with kernels.PARALLEL_LOCK:  # numba's default threading layer is not thread-safe
        jit.call(_kernels[law_name], f"{law_name} episode", np.ascontiguousarray(batch.state),
                 *(np.ascontiguousarray(v, dtype=float) for v in batch.plant),
                 np.ascontiguousarray(batch.first_observation), batch.reference, batch.force,
                 batch.force_moment, batch.voltage_limit, batch.dead_zone, batch.delay, batch.noise,
                 batch.noise_row, np.ascontiguousarray(params, dtype=float), batch.max_voltage, batch.dt,
                 batch.substeps, batch.tilt_limit, batch.error_limit, kernels.Weights.of(batch.weights),
                 out_ise, out_steps)
    return out_ise, out_steps
