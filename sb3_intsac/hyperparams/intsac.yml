# IntegerSAC (`--algo intsac`), read by `python -m sb3_intsac.train` when -conf is not given.
#
# Where the numbers come from: rl_zoo3's tuned SAC settings (rl-baselines3-zoo hyperparams/sac.yml), with
#   - gSDE removed (use_sde, log_std_init, use_expln): the integer policy has none of them;
#   - ent_coef fixed to the reference temperatures (Reacher 0.005, Hopper 0.05, HalfCheetah 0.02,
#     Walker2D 0.06), the same as the continuous baseline in sac.yml.
# The grid of a Box action space is not set here: the launcher adds policy_kwargs n_bins from --n-bins
# (default 17). An entry may also hold `n_bins: <int>`, used when --n-bins is not given.
# An env without an entry of its own (Discrete, MultiDiscrete or Box) uses `default`.

default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# rl_zoo3 sac.yml Pendulum-v1 (ent_coef 'auto': target_entropy_fraction of the maximal entropy)
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3

# rl_zoo3 sac.yml `pybullet-defaults` (HalfCheetahBulletEnv-v0), without gSDE, ent_coef 0.02
HalfCheetahBulletEnv-v0: &pybullet-defaults
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 7.3e-4
  buffer_size: 300000
  batch_size: 256
  ent_coef: 0.02
  gamma: 0.98
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  learning_starts: 10000
  policy_kwargs: "dict(net_arch=[400, 300])"

# rl_zoo3 sac.yml: pybullet-defaults with a linear learning rate schedule; ent_coef 0.05
HopperBulletEnv-v0:
  <<: *pybullet-defaults
  learning_rate: lin_7.3e-4
  ent_coef: 0.05

# rl_zoo3 sac.yml: pybullet-defaults with a linear learning rate schedule; ent_coef 0.06
Walker2DBulletEnv-v0:
  <<: *pybullet-defaults
  learning_rate: lin_7.3e-4
  ent_coef: 0.06

# rl_zoo3 sac.yml: pybullet-defaults with 3e5 steps; ent_coef 0.005
ReacherBulletEnv-v0:
  <<: *pybullet-defaults
  n_timesteps: !!float 3e5
  ent_coef: 0.005

# PowerGym Volt-Var control (sb3_intsac.envs.powergym): MultiDiscrete actions (capacitors, regulator taps,
# discrete batteries), so no n_bins; one episode is one day of 24 steps.
# Not tuned: upstream PowerGym (siemens/powergym) ships no training script or hyperparameters, so these are
# SB3's SAC defaults (ent_coef 'auto': target_entropy_fraction of the maximal entropy) with a 1e5-step
# budget as a starting point. Tune with -optimize (docs/training.md) before quoting results.
PowerGym-13Bus-v0: &powergym-defaults
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

PowerGym-34Bus-v0:
  <<: *powergym-defaults

PowerGym-123Bus-v0:
  <<: *powergym-defaults

# 8573 observations: SB3's default buffer of 1e6 transitions would take 64 GiB (observations and next
# observations, float32); 1e5 (the whole budget) takes 6.4 GiB.
PowerGym-8500Node-v0:
  <<: *powergym-defaults
  buffer_size: 100000
