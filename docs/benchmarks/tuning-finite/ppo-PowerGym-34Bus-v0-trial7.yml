# ppo-PowerGym-34Bus-v0: trial 7, validation return -18.375, number 2 by validation return of 20 finished trials
PowerGym-34Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)
  learning_rate: 0.0019268811425652678
  ent_coef: 1.0951252941065212e-08
  clip_range: 0.3
  n_epochs: 10
  max_grad_norm: 1.2389986657938008
  gamma: 0.999237495508351
  gae_lambda: 0.9991162773440139
  batch_size: 32
  n_steps: 32
