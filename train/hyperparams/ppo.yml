# PPO for SprayerRollover-v0 in rl-zoo3's format (keyed by env id; `python -m rl_zoo3.train
# --algo ppo --env rollover_gym:SprayerRollover-v0 --gym-packages rollover_gym --conf-file
# train/hyperparams/ppo.yml` reads it as it is; `python -m train.train` reads the same file).
# Residual mode: the policy corrects the driver, so the initial policy (mean 0, std
# e^-1.6 = 0.2) drives like him. The Lagrangian penalty is an env wrapper (reward - lambda
# cost) and a callback (dual ascent on lambda); the training scenarios are drawn per episode.
SprayerRollover-v0: &ppo
  n_envs: 2
  n_timesteps: 300000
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
  # training-time tightening: the cost counts LTR above 0.7 (evaluation: 0.8), a denser signal
  # sim.heightfield replace: a new field's heights replace the last one's (resets ~x1.6
  # faster in training, the ground equal to float32 rounding; evaluation builds each fresh)
  env_kwargs: {action_mode: residual, config: {cost: {ltr_limit: 0.7}, sim: {heightfield: replace}}}
  env_wrapper:
    - train.wrappers.RandomScenarioWrapper
    - rollover_gym.wrappers.LagrangianCostWrapper: {multiplier: 2.0}
  callback:
    - train.callbacks.LagrangianCallback: {budget: 0.05, lr: 0.5, init: 2.0, max_multiplier: 50.0}
rollover_gym:SprayerRollover-v0: *ppo
