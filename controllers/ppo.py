"""The PPO baseline as a fixed policy: a saved stable-baselines3 model that acts like any other
controller (batched ``act``, SB3-style ``predict``). Imports SB3 lazily (the ``rl`` extra)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.rollout import RolloutPolicy

__all__ = ["PPOPolicy", "load_ppo_policy", "RL_EXTRA_HINT"]

RL_EXTRA_HINT = "the PPO baseline needs the rl extra: pip install -c constraints.txt -e '.[rl]'"


def _sb3():
    try:
        import stable_baselines3
    except ImportError as exc:
        raise ImportError(RL_EXTRA_HINT) from exc
    return stable_baselines3


class PPOPolicy(RolloutPolicy):
    """A trained PPO model; observations ``(n, 7)`` -> normalised voltages ``(n, 1)``
    (deterministic: the mean action, clipped to [-1, 1] as SB3 does)."""

    name = "ppo"
    boundary_layer = None

    def __init__(self, model: Any, max_voltage: float = 24.0):
        self.model = model
        self.max_voltage = float(max_voltage)

    @classmethod
    def load(cls, path: str | Path, max_voltage: float = 24.0, device: str = "cpu") -> PPOPolicy:
        sb3 = _sb3()
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"no PPO model at {path} (expected a model.zip from `twsbr train-ppo`)")
        try:
            model = sb3.PPO.load(str(path), device=device)
        except Exception as exc:  # SB3 raises many kinds for a foreign or truncated zip
            raise ValueError(f"{path} is not a loadable stable-baselines3 PPO model ({type(exc).__name__}: {exc})") from None
        if model.observation_space.shape != (7,) or model.action_space.shape != (1,):
            raise ValueError(f"{path}: the model's spaces {model.observation_space} / {model.action_space} "
                             "are not those of TWSBR-v0")
        return cls(model, max_voltage)

    def act(self, obs: Any) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float32)
        single = arr.ndim == 1
        a, _ = self.model.predict(arr[None] if single else arr, deterministic=True)
        a = np.clip(np.asarray(a, dtype=float).reshape(-1, 1), -1.0, 1.0)
        return a[0] if single else a

    __call__ = act

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.act(observation).astype(np.float32), None

    def sliding_variable(self, obs: Any) -> None:
        return None

    def params_dict(self) -> dict[str, Any]:
        return {}

    def describe(self) -> dict[str, Any]:
        return {"controller": "ppo", "max_voltage": self.max_voltage}


def load_ppo_policy(path: str | Path, max_voltage: float = 24.0) -> PPOPolicy:
    return PPOPolicy.load(path, max_voltage)
