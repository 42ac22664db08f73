# intsac-PowerGym-13Bus-v0: trial 6, validation return -5.015, the best of 20 finished trials
PowerGym-13Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  learning_rate: 0.0017654788473821781
  buffer_size: 10000
  train_freq: 1
  learning_starts: 2000
  tau: 0.0016824785384946756
  ent_coef: 0.026710948237086037
  gamma: 0.999826999479913
  batch_size: 128
  gradient_steps: 1
  policy_kwargs: dict(net_arch=[256, 256], gumbel_temperature=0.22145204148792186,
    gumbel_rao_samples=1)
