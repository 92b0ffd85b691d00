"""Reinforcement learning on the native vector env: the algorithms (`algorithms`), the training
loop with its checkpoints and held-out evaluation (`training`), rl-zoo3's hyperparameter files
(`zoo`) and agents reported over seeds (`seeds`). Everything here needs the ``rl`` extra only
where it trains or loads an agent: importing a module does not import torch."""
