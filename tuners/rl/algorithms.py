"""The SB3 algorithms ``twsbr train-rl`` trains, and what each needs by default.

The one list both the training loop (`twsbr_gym.tuners.rl.training`) and rl-zoo3's files
(`twsbr_gym.tuners.rl.zoo`) check an algorithm against: neither imports the other for it."""

from __future__ import annotations

__all__ = ["ALGORITHMS", "OFF_POLICY", "DEFAULT_ENVS"]

ALGORITHMS = ("ppo", "sac", "td3")
"""The algorithms ``twsbr train-rl --algo`` trains (SB3's)."""
OFF_POLICY = ("sac", "td3")
DEFAULT_ENVS = {"ppo": 8, "sac": 1, "td3": 1}
"""Sub-envs by default: PPO's 8 x 2048-step rollouts; one for SAC and TD3 (one gradient step per
env-step, as their papers and SB3 run them)."""
