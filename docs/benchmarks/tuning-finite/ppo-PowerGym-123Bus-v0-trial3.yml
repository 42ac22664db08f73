# ppo-PowerGym-123Bus-v0: trial 3, validation return -11.642, number 2 by validation return of 20 finished trials
PowerGym-123Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.Tanh)
  learning_rate: 1.2298898791740298e-05
  ent_coef: 1.5445889976016646e-07
  clip_range: 0.4
  n_epochs: 5
  max_grad_norm: 1.718863642225534
  gamma: 0.9102316111607618
  gae_lambda: 0.9998200579623415
  batch_size: 256
  n_steps: 4096
