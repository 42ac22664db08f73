# intsac-PowerGym-13Bus-v0: trial 17, validation return -5.936, number 2 by validation return of 20 finished trials
PowerGym-13Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  learning_rate: 0.00037970985355867626
  buffer_size: 10000
  train_freq: 5
  learning_starts: 100
  tau: 0.012487909416205138
  n_steps: 2
  ent_coef: 0.21906375234202907
  gamma: 0.9859285118384509
  batch_size: 128
  gradient_steps: 5
  policy_kwargs: dict(net_arch=[256, 256], gumbel_temperature=0.10578190092996739,
    gumbel_rao_samples=1)
