# rl-zoo3 hyperparameters of PPO on TWSBR-v0 (the robot on its Monte-Carlo task distribution).
# The values are SB3's defaults, the ones `twsbr train-rl --algo ppo` trains with; the same file
# drives both trainers:
#   python -m rl_zoo3.train --algo ppo --env TWSBR-v0 --gym-packages twsbr_gym --conf-file <this file>
#   twsbr train-rl --algo ppo --hyperparams <this file>
TWSBR-v0:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 8
  env_kwargs:
    scenario: monte-carlo
    reference: random
  n_steps: 2048
  batch_size: 64
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
