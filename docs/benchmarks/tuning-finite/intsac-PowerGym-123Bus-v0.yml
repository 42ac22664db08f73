# intsac-PowerGym-123Bus-v0: trial 0, validation return -40.096, the best of 5 finished trials
PowerGym-123Bus-v0:
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  learning_rate: 0.00044225442259978486
  buffer_size: 1000000
  train_freq: 5
  learning_starts: 500
  tau: 0.032116188068442096
  n_steps: 2
  target_entropy_fraction: 0.7915027174721327
  ent_coef: auto
  gamma: 0.9935188833448942
  batch_size: 256
  gradient_steps: 5
  policy_kwargs: dict(net_arch=[400, 300], gumbel_temperature=0.1062440803308903,
    gumbel_rao_samples=1)
  normalize: dict(norm_obs=True, norm_reward=False)
