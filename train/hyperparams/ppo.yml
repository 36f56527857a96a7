# PPO for SprayerRollover-v0 (rl-zoo style: keyed by env id). Residual mode: the policy
# corrects the driver, so the initial policy (mean 0, std e^-1.6 = 0.2) drives like him.
SprayerRollover-v0:
  n_envs: 2
  policy: MlpPolicy
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.6}
  normalize: true
  lagrangian: {budget: 0.05, lr: 0.5, init: 2.0, max_multiplier: 50.0}
  # training-time tightening: the cost counts LTR above 0.7 (evaluation: 0.8), a denser signal
  env_kwargs: {action_mode: residual, config: {cost: {ltr_limit: 0.7}}}
  eval_freq: 10000
  eval_episodes: 4
