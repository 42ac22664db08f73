# intsac-PowerGym-123Bus-v0: trial 19, validation return -16.086, the best of 20 finished trials
PowerGym-123Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  learning_rate: 0.0009791919250886954
  buffer_size: 1000000
  train_freq: 5
  learning_starts: 500
  tau: 0.07293288678329152
  n_steps: 1
  ent_coef: 0.027615139462613583
  gamma: 0.995164719629538
  batch_size: 256
  gradient_steps: 5
  policy_kwargs: dict(net_arch=[256, 256], gumbel_temperature=0.5572716906130033,
    gumbel_rao_samples=1)
  normalize: dict(norm_obs=True, norm_reward=False)
