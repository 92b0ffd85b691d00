# rl-zoo3 hyperparameters of TD3 on TWSBR-v0 (the robot on its Monte-Carlo task distribution).
# SB3's defaults with rl-zoo's Gaussian exploration noise of 0.1, the ones
# `twsbr train-rl --algo td3` trains with; the same file drives both trainers:
#   python -m rl_zoo3.train --algo td3 --env TWSBR-v0 --gym-packages twsbr_gym --conf-file <this file>
#   twsbr train-rl --algo td3 --hyperparams <this file>
TWSBR-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  env_kwargs:
    scenario: monte-carlo
    reference: random
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 100
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[400, 300])"
