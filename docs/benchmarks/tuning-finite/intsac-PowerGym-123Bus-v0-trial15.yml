# intsac-PowerGym-123Bus-v0: trial 15, validation return -23.350, number 2 by validation return of 20 finished trials
PowerGym-123Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  learning_rate: 0.0003864667556581392
  buffer_size: 1000000
  train_freq: 5
  learning_starts: 500
  tau: 0.023079630896019557
  n_steps: 2
  ent_coef: 0.07976525539148499
  gamma: 0.9993637431739844
  batch_size: 512
  gradient_steps: 5
  policy_kwargs: dict(net_arch=[64, 64], gumbel_temperature=0.5531233900779218, gumbel_rao_samples=1)
  normalize: dict(norm_obs=True, norm_reward=False)
