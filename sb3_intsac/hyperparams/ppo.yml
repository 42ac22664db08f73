# Discretized PPO baseline (`--algo ppo`), read by `python -m sb3_intsac.train` when -conf is not given.
#
# For a Box action space the launcher wraps the env in sb3_intsac.wrappers.Discretize with --n-bins
# (default 17) points per dimension, the same endpoint grid intsac uses, so PPO sees MultiDiscrete actions
# and learns a categorical policy. The wrapper is recorded in the run's config.yml (env_wrapper, n_bins).
# An entry may also hold `n_bins: <int>`, used when --n-bins is not given.
#
# Where the numbers come from: rl_zoo3's hyperparams/ppo.yml (rl-baselines3-zoo, tuned entries), with gSDE
# removed (use_sde, sde_sample_freq, log_std_init): a categorical policy has none of them.
# An env without an entry of its own uses `default`.

default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# rl_zoo3 ppo.yml Pendulum-v1, without gSDE
Pendulum-v1:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 1024
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 1e-3
  clip_range: 0.2

# rl_zoo3 ppo.yml `pybullet-defaults` (HalfCheetahBulletEnv-v0), without gSDE
HalfCheetahBulletEnv-v0: &pybullet-defaults
  normalize: true
  n_envs: 16
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  batch_size: 128
  n_steps: 512
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-5
  clip_range: 0.4
  policy_kwargs: "dict(ortho_init=False,
                       activation_fn=nn.ReLU,
                       net_arch=dict(pi=[256, 256], vf=[256, 256])
                       )"

# rl_zoo3 ppo.yml Walker2DBulletEnv-v0, without gSDE
Walker2DBulletEnv-v0:
  <<: *pybullet-defaults
  learning_rate: !!float 3e-5
  clip_range: lin_0.4

# rl_zoo3 ppo.yml HopperBulletEnv-v0, without gSDE
HopperBulletEnv-v0:
  <<: *pybullet-defaults
  learning_rate: !!float 3e-5
  clip_range: lin_0.4

# rl_zoo3 ppo.yml ReacherBulletEnv-v0, without gSDE
ReacherBulletEnv-v0:
  normalize: true
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  batch_size: 64
  n_steps: 512
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-5
  clip_range: lin_0.4
  policy_kwargs: "dict(ortho_init=False,
                       activation_fn=nn.ReLU,
                       net_arch=dict(pi=[256, 256], vf=[256, 256])
                       )"

# PowerGym Volt-Var control (sb3_intsac.envs.powergym): MultiDiscrete actions already, nothing to
# discretize; one episode is one day of 24 steps.
# Not tuned: upstream PowerGym (siemens/powergym) ships no training script or hyperparameters, so these are
# SB3's PPO defaults with a 1e5-step budget as a starting point, the same budget as intsac.yml.
PowerGym-13Bus-v0: &powergym-defaults
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

PowerGym-34Bus-v0:
  <<: *powergym-defaults

PowerGym-123Bus-v0:
  <<: *powergym-defaults

PowerGym-8500Node-v0:
  <<: *powergym-defaults
