# rl-zoo3 hyperparameters of SAC on TWSBR-v0 (the robot on its Monte-Carlo task distribution).
# The values are SB3's defaults, the ones `twsbr train-rl --algo sac` trains with; the same file
# drives both trainers:
#   python -m rl_zoo3.train --algo sac --env TWSBR-v0 --gym-packages twsbr_gym --conf-file <this file>
#   twsbr train-rl --algo sac --hyperparams <this file>
TWSBR-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  env_kwargs:
    scenario: monte-carlo
    reference: random
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 100
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"
