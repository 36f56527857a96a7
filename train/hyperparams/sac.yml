# SAC for SprayerRollover-v0 in rl-zoo3's format (see ppo.yml).
SprayerRollover-v0: &sac
  n_envs: 1
  n_timesteps: 300000
  policy: MlpPolicy
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  learning_rate: 3.0e-4
  train_freq: 1
  gradient_steps: 1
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
    - train.callbacks.LagrangianCallback: {budget: 0.05, lr: 0.5, init: 2.0, max_multiplier: 50.0,
                                            update_every: 2000}
rollover_gym:SprayerRollover-v0: *sac
