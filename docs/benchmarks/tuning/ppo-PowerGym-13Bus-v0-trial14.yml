# ppo-PowerGym-13Bus-v0: trial 14, validation return -6.171, number 2 by validation return of 20 finished trials
PowerGym-13Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ReLU)
  learning_rate: 0.00012262945487177392
  ent_coef: 2.1496882060370904e-06
  clip_range: 0.3
  n_epochs: 20
  max_grad_norm: 0.9910620866520633
  gamma: 0.982900024359669
  gae_lambda: 0.9357246283091363
  batch_size: 64
  n_steps: 64
  normalize: true
