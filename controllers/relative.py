"""SB3's features extractor on the relative observation (needs the ``rl`` extra).

``PPO("MlpPolicy", env, policy_kwargs={"features_extractor_class": RelativeFeatures})`` (and the
same for SAC or TD3) trains on ``(x - x_ref, x_dot - x_ref_dot, theta, theta_dot, x_ref_dot,
x_ref_ddot)`` (`twsbr_gym.observations`) while the env, the vector env and every evaluation keep
the env's own seven observations: the map lives inside the policy, so a saved ``model.zip`` acts
on plain observations (``twsbr evaluate --controller sb3 --params model.zip`` judges it like any
agent) and is translation invariant by construction. ``twsbr train-rl --observation relative``
uses it (not with ``--mirror``, whose sign reads the absolute ``x_ref``).
"""

from __future__ import annotations

import gymnasium as gym
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from twsbr_gym.observations import RELATIVE

__all__ = ["RelativeFeatures", "is_relative"]


class RelativeFeatures(BaseFeaturesExtractor):
    """The env's observation ``(n, 7)`` -> its relative form ``(n, 6)``; no trainable parameters."""

    def __init__(self, observation_space: gym.spaces.Box):
        if observation_space.shape != (7,):
            raise ValueError(f"RelativeFeatures reads a TWSBR observation (7 components), got {observation_space}")
        super().__init__(observation_space, features_dim=RELATIVE.shape[1])
        self.register_buffer("relative", th.tensor(RELATIVE, dtype=th.float32), persistent=False)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return observations.to(self.relative.dtype) @ self.relative


def is_relative(model) -> bool:
    """Whether an SB3 model's policy reads the relative observation (PPO's policy holds its
    extractor; SAC's and TD3's hold one in the actor and in the critic)."""
    policy = model.policy
    holders = [policy, getattr(policy, "actor", None), getattr(policy, "critic", None)]
    return any(isinstance(getattr(h, "features_extractor", None), RelativeFeatures) for h in holders)
