# intsac-PowerGym-123Bus-v0: trial 2, validation return -63.130, the best of 20 finished trials
PowerGym-123Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  learning_rate: 0.0010389573679608995
  buffer_size: 1000000
  train_freq: 9
  learning_starts: 2000
  tau: 0.010343357015901954
  ent_coef: 0.00495100965782754
  gamma: 0.9948123930144287
  batch_size: 1024
  gradient_steps: 9
  policy_kwargs: dict(net_arch=[64, 64], gumbel_temperature=0.9461505688650247, gumbel_rao_samples=1)
