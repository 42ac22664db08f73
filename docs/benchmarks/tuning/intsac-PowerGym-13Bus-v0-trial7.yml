# intsac-PowerGym-13Bus-v0: trial 7, validation return -5.358, number 2 by validation return of 20 finished trials
PowerGym-13Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  learning_rate: 0.00021053555407514308
  buffer_size: 10000
  train_freq: 4
  learning_starts: 2000
  tau: 0.0030777955649068907
  ent_coef: 0.23131273215607154
  gamma: 0.9983398625334093
  batch_size: 1024
  gradient_steps: 4
  policy_kwargs: dict(net_arch=[256, 256], gumbel_temperature=0.4282610198947156,
    gumbel_rao_samples=1)
  normalize: dict(norm_obs=True, norm_reward=False)
