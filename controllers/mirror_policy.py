"""A PPO actor-critic that acts in the mirror image when the reference lies behind (needs the
``rl`` extra).

The robot and its task are odd under the mirror ``M: (x, x_dot, theta, theta_dot, x_ref, x_ref_dot,
x_ref_ddot, Va, F) -> -(...)``: the equations of motion are (``sin`` odd, ``cos`` even), the
termination and reward are even, and every training distribution of the env (step amplitudes,
sine amplitudes, pushes, noise) is symmetric about zero. A -1 m step is the mirror image of a
+1 m step, so a policy that has learned one has learned both, if it looks at the other in the
mirror. `MirrorPolicy` is SB3's ``ActorCriticPolicy`` with

    sigma = +1 if x_ref >= 0 else -1,    mean(o) = sigma mu(sigma o),    V(o) = v(sigma o)

where ``mu`` and ``v`` are the usual MLP heads (``x_ref`` is observation 4). Where the reference
is ahead (or zero) it is the plain policy; where it is behind, the mirrored one. Its parameters
are those of ``MlpPolicy``: ``train-ppo --init-model ... --mirror`` starts it from a trained
agent, and ``--timesteps 0`` only converts one.
"""

from __future__ import annotations

import torch as th
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy

__all__ = ["MirrorPolicy", "REFERENCE_INDEX"]

REFERENCE_INDEX = 4
"""The observation's reference position ``x_ref`` [m]."""


class MirrorPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` on the mirror image of observations whose reference lies behind."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise ValueError("MirrorPolicy needs a Box action space (a diagonal Gaussian)")

    def _heads(self, obs: th.Tensor) -> tuple[Distribution, th.Tensor]:
        sigma = th.where(obs[:, REFERENCE_INDEX : REFERENCE_INDEX + 1] >= 0, 1.0, -1.0).to(obs.dtype)
        latent_pi, latent_vf = self.mlp_extractor(self.extract_features(obs * sigma))
        mean = sigma * self.action_net(latent_pi)
        return self.action_dist.proba_distribution(mean, self.log_std), self.value_net(latent_vf)

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        distribution, values = self._heads(obs)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    def evaluate_actions(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        distribution, values = self._heads(obs)
        return values, distribution.log_prob(actions), distribution.entropy()

    def get_distribution(self, obs: th.Tensor) -> Distribution:
        return self._heads(obs)[0]

    def predict_values(self, obs: th.Tensor) -> th.Tensor:
        return self._heads(obs)[1]
