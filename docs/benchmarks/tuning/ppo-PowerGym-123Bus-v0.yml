# ppo-PowerGym-123Bus-v0: trial 5, validation return -12.061, the best of 20 finished trials
PowerGym-123Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=dict(pi=[64], vf=[64]), activation_fn=nn.ReLU)
  learning_rate: 0.0003864526132219768
  ent_coef: 0.00021443710576235598
  clip_range: 0.4
  n_epochs: 10
  max_grad_norm: 0.8219420783066405
  gamma: 0.9992941724281473
  gae_lambda: 0.9891882327719905
  batch_size: 32
  n_steps: 4096
