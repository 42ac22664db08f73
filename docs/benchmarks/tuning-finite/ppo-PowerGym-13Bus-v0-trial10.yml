# ppo-PowerGym-13Bus-v0: trial 10, validation return -5.201, number 2 by validation return of 20 finished trials
PowerGym-13Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ReLU)
  learning_rate: 0.00010406531810468462
  ent_coef: 1.5862627355961528e-07
  clip_range: 0.4
  n_epochs: 10
  max_grad_norm: 0.4561931012280649
  gamma: 0.8658466192159875
  gae_lambda: 0.9992297198629181
  batch_size: 16
  n_steps: 256
