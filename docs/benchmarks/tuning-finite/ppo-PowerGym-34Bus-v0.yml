# ppo-PowerGym-34Bus-v0: trial 12, validation return -17.544, the best of 20 finished trials
PowerGym-34Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)
  learning_rate: 0.0008172611632229064
  ent_coef: 8.927309757656861e-07
  clip_range: 0.3
  n_epochs: 10
  max_grad_norm: 1.5464040228748313
  gamma: 0.9998883991555637
  gae_lambda: 0.9360245493498347
  batch_size: 16
  n_steps: 32
