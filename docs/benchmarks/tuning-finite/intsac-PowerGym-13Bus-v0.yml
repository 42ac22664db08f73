# intsac-PowerGym-13Bus-v0: trial 15, validation return -5.760, the best of 20 finished trials
PowerGym-13Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  learning_rate: 0.0007416650541058643
  buffer_size: 10000
  train_freq: 6
  learning_starts: 100
  tau: 0.03049856021733065
  n_steps: 2
  ent_coef: 0.012145778960468895
  gamma: 0.9998662370701503
  batch_size: 256
  gradient_steps: 6
  policy_kwargs: dict(net_arch=[256, 256], gumbel_temperature=0.11614504325185679,
    gumbel_rao_samples=1)
  normalize: true
