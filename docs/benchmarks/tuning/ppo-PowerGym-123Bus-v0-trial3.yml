# ppo-PowerGym-123Bus-v0: trial 3, validation return -14.383, number 2 by validation return of 20 finished trials
PowerGym-123Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=dict(pi=[64], vf=[64]), activation_fn=nn.ReLU)
  learning_rate: 0.00024647205362511755
  ent_coef: 0.0014957019359729225
  clip_range: 0.4
  n_epochs: 10
  max_grad_norm: 1.4772026029290337
  gamma: 0.998551542180483
  gae_lambda: 0.91483066337768
  batch_size: 4
  n_steps: 4096
