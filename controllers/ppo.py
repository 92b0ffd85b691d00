"""PPO adapter (the ``rl`` extra): not yet built."""

from __future__ import annotations


def load_ppo_policy(path, max_voltage: float = 24.0):
    raise ValueError("the PPO baseline is not in this release yet; --controller ppo will load a model.zip "
                     "from `twsbr train-ppo` once it lands")
