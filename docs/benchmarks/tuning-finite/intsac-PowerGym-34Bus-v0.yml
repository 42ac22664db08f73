# intsac-PowerGym-34Bus-v0: trial 12, validation return -7.529, the best of 20 finished trials
PowerGym-34Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  learning_rate: 0.0018461147074402403
  buffer_size: 10000
  train_freq: 10
  learning_starts: 500
  tau: 0.06286735701779929
  n_steps: 2
  ent_coef: 0.004477633209128823
  gamma: 0.9900651070467008
  batch_size: 128
  gradient_steps: 10
  policy_kwargs: dict(net_arch=[256, 256], gumbel_temperature=1.4096238640823338,
    gumbel_rao_samples=1)
  normalize: dict(norm_obs=True, norm_reward=False)
