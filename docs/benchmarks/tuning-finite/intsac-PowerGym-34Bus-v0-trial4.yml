# intsac-PowerGym-34Bus-v0: trial 4, validation return -8.067, number 2 by validation return of 20 finished trials
PowerGym-34Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  learning_rate: 0.0015570553598730887
  buffer_size: 10000
  train_freq: 9
  learning_starts: 500
  tau: 0.047645483483979664
  n_steps: 2
  ent_coef: 0.01153750925661606
  gamma: 0.9994549966637497
  batch_size: 128
  gradient_steps: 9
  policy_kwargs: dict(net_arch=[256, 256], gumbel_temperature=0.35599847041745747,
    gumbel_rao_samples=1)
  normalize: true
