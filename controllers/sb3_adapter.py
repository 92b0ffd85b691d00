"""An SB3 ``VecEnv`` over the native
[`twsbr_gym.vector_env.TWSBRVectorEnv`][twsbr_gym.vector_env.TWSBRVectorEnv] (the ``rl`` extra).

Stable-baselines3 does not accept a Gymnasium ``VectorEnv``; this adapter gives it the semantics
of SB3's own ``DummyVecEnv`` over the same env (tested against it): the vector env runs with
``SAME_STEP`` autoreset, ``infos[i]["terminal_observation"]`` holds the final observation of a
finished episode, ``infos[i]["TimeLimit.truncated"]`` tells a time limit from a fall, ``seed``
and ``set_options`` apply at the next ``reset``. ``get_attr``/``set_attr``/``env_method`` act on
the vector env itself (one value per index), ``env_is_wrapped`` is False (no Gymnasium wrappers).

A residual agent's env (``residual``, a `twsbr_gym.controllers.policy_ref.ResidualRecord`): the
agent's action ``r`` becomes ``clip(base(obs) + bound * r, -1, 1)`` before the vector env
steps, the base acting on the float64 observation as in every evaluation and told of every
episode's start (the episode contract).
"""

from __future__ import annotations

import pickle
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from twsbr_gym.controllers.residual import residual_action
from twsbr_gym.rollout import begin_episodes
from twsbr_gym.vector_env import TWSBRVectorEnv

__all__ = [
    "SB3VecEnv",
    "make_sb3_vec_env",
    "ALGORITHM_STATE",
    "algorithm_state",
    "restore_algorithm_state",
    "REPLAY_STATE",
    "replay_state",
    "restore_replay_state",
]

ALGORITHM_STATE = (
    "num_timesteps",
    "_n_updates",
    "_episode_num",
    "_last_obs",
    "_last_episode_starts",
    "_last_original_obs",
    "ep_info_buffer",
    "ep_success_buffer",
)
"""What of an SB3 algorithm a bit-identical resume needs beyond its saved ``model.zip``: SB3 keeps
these on the algorithm object, some of them private. The one place the project touches SB3's
internals; ``tests/test_ppo.py`` fails if SB3 stops having any of them."""


def algorithm_state(model: Any) -> dict[str, Any]:
    """The attributes of `ALGORITHM_STATE` of an SB3 algorithm (a ``RuntimeError`` naming
    those it lacks: a resume would not be bit-identical with this version of SB3)."""
    _require(model, [k for k in ALGORITHM_STATE if not hasattr(model, k)])
    return {k: getattr(model, k) for k in ALGORITHM_STATE}


def _require(obj: Any, missing: list[str]) -> None:
    """Refuse to checkpoint ``obj`` when SB3 no longer has the internals named in ``missing``."""
    if missing:
        import stable_baselines3

        raise RuntimeError(
            f"stable-baselines3 {stable_baselines3.__version__} has no {missing} on {type(obj).__name__}: "
            "its training state cannot be checkpointed"
        )


def restore_algorithm_state(model: Any, state: dict[str, Any]) -> None:
    """Put back what `algorithm_state` took (the same keys, or a ``ValueError``)."""
    if sorted(state) != sorted(ALGORITHM_STATE):
        raise ValueError(f"an algorithm state holds {sorted(ALGORITHM_STATE)}, got {sorted(state)}")
    for key in ALGORITHM_STATE:
        setattr(model, key, state[key])


REPLAY_STATE = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
"""The arrays of SB3's ``ReplayBuffer`` (with its ``pos`` and ``full``) that a bit-identical
resume of SAC or TD3 needs: SB3 saves the buffer apart from ``model.zip``."""


def replay_state(buffer: Any) -> dict[str, Any]:
    """The filled part of a replay buffer (a ``RuntimeError`` naming what this SB3 lacks)."""
    _require(buffer, [k for k in (*REPLAY_STATE, "pos", "full", "buffer_size") if getattr(buffer, k, None) is None])
    filled = buffer.buffer_size if buffer.full else buffer.pos
    return {
        "pos": int(buffer.pos),
        "full": bool(buffer.full),
        "arrays": {k: np.array(getattr(buffer, k)[:filled]) for k in REPLAY_STATE},
    }


def restore_replay_state(buffer: Any, state: dict[str, Any]) -> None:
    """Put back what `replay_state` took into a fresh buffer of the same size."""
    for key in REPLAY_STATE:
        rows = state["arrays"][key]
        getattr(buffer, key)[: len(rows)] = rows
    buffer.pos, buffer.full = state["pos"], state["full"]


_SCALAR_INFO = (
    "t",
    "voltage",
    "saturated",
    "tracking_error",
    "fallen",
    "lost",
    "numerical_blowup",
    "force",
    "payload_mass",
    "payload_position",
)


class SB3VecEnv(VecEnv):
    """SB3 view of a native TWSBR vector env: ``SB3VecEnv(gym.make_vec("TWSBR-v0", num_envs=n))``.

    SB3 expects ``SAME_STEP`` autoreset; a vector env in another mode is switched to it (the env is
    SB3's from then on; SB3 resets it before its first step). ``make_sb3_vec_env(n, **kwargs)``
    builds both in one call; SB3's own ``make_vec_env("TWSBR-v0", n_envs=n)`` (a ``DummyVecEnv``
    of single envs) gives the same episodes, slower."""

    def __init__(self, venv: TWSBRVectorEnv, residual: Any = None):
        venv = getattr(venv, "unwrapped", venv)
        if not isinstance(venv, TWSBRVectorEnv):
            raise ValueError(
                f"SB3VecEnv takes a TWSBR vector env (gym.make_vec('TWSBR-v0', num_envs=n)), got {type(venv).__name__}"
            )
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:  # SB3 resets before its first step
            venv.autoreset_mode = AutoresetMode.SAME_STEP
            venv.metadata = {**venv.metadata, "autoreset_mode": AutoresetMode.SAME_STEP}
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None
        self.render_mode = None
        self.residual = residual
        self._base = None if residual is None else residual.build_base()
        self._obs: np.ndarray | None = None  # the last float64 observations: what the base acts on

    def __getstate__(self) -> dict[str, Any]:
        """A checkpoint's copy: a base that cannot be pickled (a user's law, in its host) is
        rebuilt from its record on unpickling; a built-in keeps its memory."""
        state = dict(self.__dict__)
        try:
            pickle.dumps(self._base)
        except Exception:  # noqa: BLE001  (what a law's proxy raises when pickled: any kind)
            state["_base"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.residual is not None and self._base is None:
            self._base = self.residual.build_base()

    def _per_env_all(self, info: dict[str, Any]) -> list[dict[str, Any]]:
        """The vector env's info arrays as one dict per sub-env (keys present where masked in)."""
        n = self.num_envs
        cols = {k: info[k].tolist() for k in _SCALAR_INFO if k in info}
        masks = {k: info[f"_{k}"].tolist() if f"_{k}" in info else [True] * n for k in cols}
        return [{k: v[i] for k, v in cols.items() if masks[k][i]} for i in range(n)]

    def reset(self) -> np.ndarray:
        seeds = list(self._seeds)
        seed: Any = None if all(s is None for s in seeds) else seeds
        groups: dict[str, list[int]] = {}
        for i, opt in enumerate(self._options):
            groups.setdefault(repr(sorted(opt.items())) if opt else "", []).append(i)
        if len(groups) == 1:
            obs, info = self.venv.reset(seed=seed, options=dict(self._options[0]) or None)
        else:  # different options per env: reset each group with its mask
            for idx in groups.values():
                mask = np.zeros(self.num_envs, dtype=bool)
                mask[idx] = True
                opts = {**self._options[idx[0]], "reset_mask": mask}
                obs, info = self.venv.reset(seed=seed, options=opts)
        self.reset_infos = self._per_env_all(info)
        self._reset_seeds()
        self._reset_options()
        self._observed(obs, np.ones(self.num_envs, dtype=bool))
        return obs.astype(np.float32)

    def _observed(self, obs: np.ndarray, starts: np.ndarray) -> None:
        """Keep what the base acts on next, and tell it which rows begin an episode."""
        self._obs = np.array(obs, dtype=float)
        if self._base is not None and starts.any():
            begin_episodes(self._base, starts)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=float).reshape(self.num_envs, -1)
        if self._base is not None:
            actions = residual_action(self._base, self._obs, actions, self.residual.bound)
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        self._observed(obs, dones)
        infos = self._per_env_all(info)
        time_limit = (truncated & ~terminated).tolist()
        for i, d in enumerate(infos):
            d["TimeLimit.truncated"] = time_limit[i]
            if dones[i]:
                d["terminal_observation"] = info["final_obs"][i].astype(np.float32)
                self.reset_infos[i] = {"t": 0.0}
        return obs.astype(np.float32), rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def make_sb3_vec_env(n_envs: int = 8, residual: Any = None, **kwargs: Any) -> SB3VecEnv:
    """The adapter over ``TWSBRVectorEnv(n_envs, autoreset_mode=SAME_STEP, **kwargs)`` (a residual
    agent's, with ``residual``)."""
    return SB3VecEnv(TWSBRVectorEnv(n_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs), residual)
