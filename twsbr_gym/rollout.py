"""Run a (batched) policy on the vector env and record what the metrics and plots need.

`RolloutPolicy` is what a rollout needs from a policy; every policy kind declares it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from gymnasium.vector import AutoresetMode

from twsbr_gym.errors import InvalidArgument
from twsbr_gym.vector_env import TWSBRVectorEnv

__all__ = ["Trajectory", "RolloutPolicy", "begin_episodes", "rollout", "make_rollout_env"]


class RolloutPolicy(Protocol):
    """A batched policy as `rollout` uses it.

    ``act``: observations ``(n, 7)`` -> normalised actions ``(n, 1)``; ``sliding_variable``: a
    method giving the sliding variable per row for sliding-mode controllers (returning None, or
    itself None or absent, for the others); ``boundary_layer``: the
    layer ``phi`` the hitting time is measured against (None without a sliding variable);
    ``repeat_rows(k)``: a policy in which every parameter row serves ``k`` consecutive rows.

    **The episode contract.** A policy with memory (an integral, an observer, a recurrent agent)
    has ``reset(starts)``: ``starts`` is a boolean ``(n,)`` array of the rows whose episode begins,
    and every path that runs episodes calls it before the first action of each (`begin_episodes`),
    with ``n`` the number of rows the following calls of ``act`` hold. A row's memory is that row's
    only. A policy without ``reset`` is taken as memoryless."""

    boundary_layer: float | None = None

    def act(self, obs: Any) -> np.ndarray: ...

    def sliding_variable(self, obs: Any) -> np.ndarray | None:
        return None

    def repeat_rows(self, k: int) -> RolloutPolicy:
        return self


@dataclass
class Trajectory:
    """Arrays over time for ``n`` sub-envs; index ``k`` is the observation before action ``k``.

    ``x, x_dot, theta, theta_dot, x_ref, error`` [m, m/s, rad, rad/s, m, m] have shape
    ``(T + 1, n)`` (true states, noise-free); ``voltage`` [V] and ``action`` ``(T, n)``;
    ``sliding`` ``(T + 1, n)`` or None. ``steps`` is how many steps each sub-env took before it
    terminated (``T`` if it never did), ``fell`` whether it terminated, ``dt`` [s]; ``reference``
    ``(T + 1,)`` is ``x_ref`` over the whole horizon (every sub-env shares one reference)."""

    t: np.ndarray
    x: np.ndarray
    x_dot: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    x_ref: np.ndarray
    error: np.ndarray
    voltage: np.ndarray
    action: np.ndarray
    sliding: np.ndarray | None
    boundary_layer: float | None
    steps: np.ndarray
    fell: np.ndarray
    dt: float
    step_amplitude: float
    step_time: float
    reference: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.x.shape[1]

    @property
    def horizon(self) -> float:
        """Episode length ``T`` [s]."""
        return self.voltage.shape[0] * self.dt

    def alive(self) -> np.ndarray:
        """``(T + 1, n)``: True where sample ``k`` was observed before termination."""
        k = np.arange(self.x.shape[0])[:, None]
        return k <= self.steps[None, :]

    def select(self, idx: Any) -> Trajectory:
        """The trajectory of some sub-envs."""

        def pick(a):
            return None if a is None else a[:, idx]

        return Trajectory(
            self.t,
            pick(self.x),
            pick(self.x_dot),
            pick(self.theta),
            pick(self.theta_dot),
            pick(self.x_ref),
            pick(self.error),
            pick(self.voltage),
            pick(self.action),
            pick(self.sliding),
            self.boundary_layer,
            self.steps[idx],
            self.fell[idx],
            self.dt,
            self.step_amplitude,
            self.step_time,
            self.reference,
        )

    def to_columns(self, i: int = 0) -> dict[str, np.ndarray]:
        """One sub-env's trajectory as CSV-ready columns (cut at its termination)."""
        n = int(self.steps[i]) + 1
        cols = {
            "t": self.t[:n],
            "x": self.x[:n, i],
            "x_dot": self.x_dot[:n, i],
            "theta": self.theta[:n, i],
            "theta_dot": self.theta_dot[:n, i],
            "x_ref": self.x_ref[:n, i],
            "error": self.error[:n, i],
            "voltage": np.append(self.voltage[: n - 1, i], np.nan),
        }
        if self.sliding is not None:
            cols["sliding"] = self.sliding[:n, i]
        return cols


def begin_episodes(policy: Any, starts: Any) -> None:
    """The episode contract: tell ``policy`` which rows begin an episode (``reset(starts)``,
    ``starts`` a boolean ``(n,)`` array), if it has memory to clear; a policy without ``reset``
    is memoryless and is told nothing."""
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset(np.array(starts, dtype=bool))


def make_rollout_env(num_envs: int, **kwargs: Any) -> TWSBRVectorEnv:
    """A vector env without autoreset, for recorded episodes."""
    return TWSBRVectorEnv(num_envs, autoreset_mode=AutoresetMode.DISABLED, **kwargs)


def check_control_period(policy: Any, dt: float) -> None:
    """A policy that says what control period it was built for (``control_period`` [s], as the MPC
    does) runs only on an env of that ``dt``: one discretised for 0.01 s would silently misbehave
    at 0.02 s."""
    period = getattr(policy, "control_period", None)
    if period is not None and not math.isclose(period, dt, rel_tol=1e-9):
        label = getattr(policy, "label", None)
        raise InvalidArgument(
            "policy",
            f"{label + ': ' if isinstance(label, str) else ''}the policy was built for a control period of {float(period):g} s "
            f"and the env steps {dt:g} s: build it with dt={dt:g}",
        )


def _hold_where_ended(rec: dict[str, np.ndarray], sliding: np.ndarray | None, steps: np.ndarray, horizon: int) -> Any:
    """Every recorded row held at its sub-env's last step from then on (in place), the tracking
    error added; the sliding variable held alike (returned)."""
    last = np.minimum(np.arange(horizon + 1)[:, None], steps[None, :])
    for key in list(rec):
        rec[key] = np.take_along_axis(rec[key], last, axis=0)
    rec["error"] = rec["x_ref"] - rec["x"]
    return None if sliding is None else np.take_along_axis(sliding, last, axis=0)


def _shared_reference(ref: Any, horizon: int, dt: float) -> np.ndarray | None:
    """The reference every sub-env shares, ``(horizon + 1,)`` [m]; None for a random one (it
    differs per sub-env: see the trajectory's ``x_ref``)."""
    if ref.random:
        return None
    return np.broadcast_to(np.asarray(ref(np.arange(horizon + 1) * dt)[0], dtype=float), (horizon + 1,)).copy()


def _finite_actions(actions: Any, alive: np.ndarray) -> np.ndarray:
    """A policy's actions as ``(n, 1)`` floats, non-finite ones made finite (NaN 0, +-inf +-1),
    and zero for sub-envs already down."""
    a = np.asarray(actions, dtype=float).reshape(alive.size, 1)
    if not np.isfinite(a).all():
        a = np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=-1.0)
    return np.where(alive[:, None], a, 0.0)


def rollout(
    policy: RolloutPolicy, env: TWSBRVectorEnv, *, seed: Any = None, options: dict | None = None, max_steps: int | None = None
) -> Trajectory:
    """Run ``policy.act`` (observations ``(n, 7)`` -> actions ``(n, 1)``) for one episode per
    sub-env. Sub-envs that terminate are held at zero action and masked from then on."""
    if env.autoreset_mode != AutoresetMode.DISABLED:
        raise ValueError("rollout needs a vector env with autoreset_mode=DISABLED (see make_rollout_env)")
    check_control_period(policy, env.dt)
    obs, _ = env.reset(seed=seed, options=options)
    n = env.num_envs
    begin_episodes(policy, (options or {}).get("reset_mask", np.ones(n, dtype=bool)))
    horizon = int(max_steps or env.max_episode_steps)
    if "reset_mask" not in (options or {}):  # the same noise, drawn in one call per generator
        env.prefetch_noise(horizon)
    recorded = ("x", "x_dot", "theta", "theta_dot", "x_ref")
    rec = {k: np.full((horizon + 1, n), np.nan) for k in recorded}
    volt = np.zeros((horizon, n))
    act = np.zeros((horizon, n))
    slide_fn = getattr(policy, "sliding_variable", None)  # a method, None, or absent
    sliding = np.full((horizon + 1, n), np.nan) if slide_fn is not None and slide_fn(obs) is not None else None
    alive, steps, fell = np.ones(n, dtype=bool), np.full(n, horizon), np.zeros(n, dtype=bool)

    def record(k, o):  # every sub-env; those already down are overwritten with their last values below
        st = env.state
        for j, key in enumerate(recorded[:4]):
            rec[key][k] = st[:, j]
        rec["x_ref"][k] = env.reference_now()[0]
        if sliding is not None:
            sliding[k] = slide_fn(o)

    record(0, obs)
    for k in range(horizon):
        a = _finite_actions(policy.act(obs), alive)
        obs, _, term, _, info = env.step(a)
        volt[k] = np.where(alive, info["voltage"], 0.0)
        act[k] = a[:, 0]
        newly = alive & term
        steps[newly] = k + 1
        fell |= newly
        record(k + 1, obs)
        alive &= ~term
        if not alive.any():
            break
    sliding = _hold_where_ended(rec, sliding, steps, horizon)
    ref = env.config.reference
    return Trajectory(
        t=np.arange(horizon + 1) * env.dt,
        voltage=volt,
        action=act,
        sliding=sliding,
        boundary_layer=getattr(policy, "boundary_layer", None),
        steps=steps,
        fell=fell,
        dt=env.dt,
        step_amplitude=ref.amplitude_for_metrics,
        step_time=ref.start_time,
        reference=_shared_reference(ref, horizon, env.dt),
        **rec,
    )
