# ppo-PowerGym-123Bus-v0: trial 13, validation return -8.066, the best of 20 finished trials
PowerGym-123Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.Tanh)
  learning_rate: 8.213077198009377e-05
  ent_coef: 0.0003446257349036663
  clip_range: 0.4
  n_epochs: 5
  max_grad_norm: 1.6074622028494616
  gamma: 0.8477759546811287
  gae_lambda: 0.9996009894629158
  batch_size: 64
  n_steps: 32
