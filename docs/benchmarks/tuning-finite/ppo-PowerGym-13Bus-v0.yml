# ppo-PowerGym-13Bus-v0: trial 12, validation return -4.973, the best of 20 finished trials
PowerGym-13Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ReLU)
  learning_rate: 0.00012279591027015524
  ent_coef: 1.056053362224332e-05
  clip_range: 0.3
  n_epochs: 10
  max_grad_norm: 0.745269693854206
  gamma: 0.8852638609512825
  gae_lambda: 0.9977729874898156
  batch_size: 8
  n_steps: 256
