# IntegerCrossQ (`--algo intcrossq`), read by `python -m sb3_intsac.train` when -conf is not given.
#
# Where the numbers come from: rl_zoo3's tuned CrossQ settings (rl-baselines3-zoo hyperparams/crossq.yml),
# adapted as intsac.yml adapts SAC's:
#   - gSDE removed (use_sde, log_std_init, use_expln): the integer policy has none of them;
#   - ent_coef fixed to the reference temperatures on PyBullet (Reacher 0.005, Hopper 0.05, HalfCheetah 0.02,
#     Walker2D 0.06), as in intsac.yml; rl_zoo3's 'auto' elsewhere (target_entropy_fraction of the maximal
#     entropy: the categorical policy's entropy is positive).
# CrossQ's own defaults hold where an entry does not say otherwise: no target networks, policy_delay 3, Adam
# betas (0.5, 0.999), BatchRenorm in actor and critics, networks pi [256, 256] and qf [1024, 1024].
# The grid of a Box action space comes from --n-bins (default 17) or an entry's `n_bins: <int>`.
# An env without an entry of its own (Discrete, MultiDiscrete or Box) uses `default`.

default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# rl_zoo3 crossq.yml Pendulum-v1
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  policy_delay: 2
  policy_kwargs: "dict(net_arch=[256, 256])"

# rl_zoo3 crossq.yml `pybullet-defaults` (HalfCheetahBulletEnv-v0), without gSDE, ent_coef 0.02
HalfCheetahBulletEnv-v0: &pybullet-defaults
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 7.3e-4
  buffer_size: 300000
  batch_size: 256
  ent_coef: 0.02
  gamma: 0.98
  train_freq: 8
  gradient_steps: 8
  learning_starts: 10000

# rl_zoo3 crossq.yml: pybullet-defaults with a linear learning rate schedule; ent_coef 0.05
HopperBulletEnv-v0:
  <<: *pybullet-defaults
  learning_rate: lin_7.3e-4
  ent_coef: 0.05

# rl_zoo3 crossq.yml: pybullet-defaults with a linear learning rate schedule; ent_coef 0.06
Walker2DBulletEnv-v0:
  <<: *pybullet-defaults
  learning_rate: lin_7.3e-4
  ent_coef: 0.06

# rl_zoo3 crossq.yml has no Reacher entry: pybullet-defaults with 3e5 steps (as intsac.yml); ent_coef 0.005
ReacherBulletEnv-v0:
  <<: *pybullet-defaults
  n_timesteps: !!float 3e5
  ent_coef: 0.005

# PowerGym Volt-Var control: as intsac.yml (not tuned, a 1e5-step budget), with the [256, 256] networks that
# rl_zoo3's crossq.yml gives the small Pendulum-v1 task (CrossQ's default [1024, 1024] critics cost about 8x
# SAC's gradient step on a CPU: docs/benchmarks/throughput_family.md); otherwise CrossQ's defaults.
PowerGym-13Bus-v0: &powergym-defaults
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[256, 256])"

PowerGym-34Bus-v0:
  <<: *powergym-defaults

PowerGym-123Bus-v0:
  <<: *powergym-defaults

# 8573 observations: a buffer of 1e5 transitions (the whole budget) takes 6.4 GiB, SB3's default 1e6 64 GiB.
PowerGym-8500Node-v0:
  <<: *powergym-defaults
  buffer_size: 100000
