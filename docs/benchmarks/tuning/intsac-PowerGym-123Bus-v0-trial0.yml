# intsac-PowerGym-123Bus-v0: trial 0, validation return -82.587, number 2 by validation return of 20 finished trials
PowerGym-123Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  learning_rate: 0.00045445225843295585
  buffer_size: 10000
  train_freq: 2
  learning_starts: 2000
  tau: 0.006277184344946322
  target_entropy_fraction: 0.23819641463063485
  ent_coef: auto
  gamma: 0.9989210183183528
  batch_size: 32
  gradient_steps: 2
  policy_kwargs: dict(net_arch=[400, 300], gumbel_temperature=0.34908088249394514,
    gumbel_rao_samples=1)
  normalize: dict(norm_obs=True, norm_reward=False)
