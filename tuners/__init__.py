"""Tuning and judging: ask/tell optimisers (`optimizers`), objectives that run a whole population
on the vector env in one batched rollout (`tuning`), the Monte-Carlo suite (`suite`, `evaluation`),
the leaderboard, the reproduction study and sweeps (`experiments`), figures and the runtime (executors,
tasks, atomic files). Imports `twsbr_gym.controllers` and `twsbr_gym`, never the command line."""
