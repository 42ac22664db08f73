# ppo-PowerGym-13Bus-v0: trial 12, validation return -5.341, the best of 20 finished trials
PowerGym-13Bus-v0:
  n_timesteps: 100000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ReLU)
  learning_rate: 0.00011623622508081826
  ent_coef: 8.61692420953221e-06
  clip_range: 0.3
  n_epochs: 20
  max_grad_norm: 1.3376559010680171
  gamma: 0.9820766385665746
  gae_lambda: 0.9112263605524054
  batch_size: 128
  n_steps: 32
  normalize: true
