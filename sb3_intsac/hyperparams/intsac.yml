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

# Classic control with Discrete actions (benchmarks.compare --preset classic). rl_zoo3 has no SAC entry for these;
# each takes its rl_zoo3 dqn.yml entry's budget, network, buffer, warm-up, batch size and update-to-data ratio
# (DQN's train_freq 4 / gradient_steps -1 is one gradient step per env step, CartPole's 256 / 128 one per two)
# and keeps SAC's defaults for the rest (learning rate, gamma, tau, ent_coef 'auto'): not tuned.
CartPole-v1:
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 64
  train_freq: 256
  gradient_steps: 128
  policy_kwargs: "dict(net_arch=[256, 256])"

Acrobot-v1: &classic-dqn-budget
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  buffer_size: 50000
  learning_starts: 0
  batch_size: 128
  train_freq: 4
  gradient_steps: 4
  policy_kwargs: "dict(net_arch=[256, 256])"

LunarLander-v3:
  <<: *classic-dqn-budget

# PowerGym Volt-Var control (sb3_intsac.envs.powergym): MultiDiscrete actions (capacitors, regulator taps,
# discrete batteries), so no n_bins; one episode is one day of 24 steps. Upstream PowerGym (siemens/powergym)
# ships no training script or hyperparameters.
# 13Bus: tuned, then chosen at the budget it runs at. Two equal-budget studies (PPO's the same), 20 trials of
# 1e4 steps each on the validation days: the first (docs/benchmarks/tuning) and one with the day's end a
# terminal state and the hour in the observation (FiniteHorizon, docs/benchmarks/tuning-finite):
#   python -m benchmarks.tune --envs PowerGym-13Bus-v0 --algos ppo intsac --trials 20 --timesteps 10000 \
#       --storage-dir docs/benchmarks/tuning/journals --out docs/benchmarks/tuning
#   python -m benchmarks.tune --envs PowerGym-13Bus-v0 --algos intsac ppo --trials 20 --timesteps 10000 \
#       --discount-range 0.8 0.9999 --params env_wrapper=sb3_intsac.wrappers.FiniteHorizon --workers 1 \
#       --storage-dir docs/benchmarks/tuning-finite/journals --out docs/benchmarks/tuning-finite
# The two best trials of each (written by --report-only --top 2) were scored again at 1e5 steps on the
# validation days, one seed each, for both learners alike (docs/benchmarks/powergym-13bus-rescore; the
# commands in docs/benchmarks/powergym-notes.md, "Entries chosen at the budget they are run at"). This is the best of them:
# trial 15 of the finite-horizon study, -5.27 at 1e5 steps (-5.760 in its study), where the first study's
# best (trial 6, -5.015 in its study, 34Bus's entry until issue 43) ends at -5.53. The file it came from is
# docs/benchmarks/tuning-finite/intsac-PowerGym-13Bus-v0.yml.
PowerGym-13Bus-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  normalize: true
  learning_rate: 0.0007416650541058643
  buffer_size: 10000
  train_freq: 6
  gradient_steps: 6
  learning_starts: 100
  tau: 0.03049856021733065
  n_steps: 2
  ent_coef: 0.012145778960468895
  gamma: 0.9998662370701503
  batch_size: 256
  policy_kwargs: "dict(net_arch=[256, 256], gumbel_temperature=0.11614504325185679, gumbel_rao_samples=1)"

# 34Bus: SB3's defaults, chosen at 1e5 steps on the validation days among four entries, as ppo.yml's 34Bus entry
# is (issue 43: the same procedure as 13Bus and 123Bus): the finite-horizon study's two best trials
# (docs/benchmarks/tuning-finite, intsac-PowerGym-34Bus-v0.yml: trial 12, -7.529 at 1e4 steps; -trial4.yml),
# the entry it had until then (13Bus's first-study best, trial 6 of docs/benchmarks/tuning) and SB3's defaults,
# one seed each at 1e5 steps: -18.35, -6.46, -5.40 and -5.29 (docs/benchmarks/powergym-34bus-rescore, the
# commands in docs/benchmarks/powergym-notes.md#34bus-the-same-rescoring):
#   python -m benchmarks.tune --envs PowerGym-34Bus-v0 --algos intsac --trials 20 --timesteps 10000 \
#       --discount-range 0.8 0.9999 --params env_wrapper=sb3_intsac.wrappers.FiniteHorizon --workers 1 --top 2 \
#       --storage-dir docs/benchmarks/tuning-finite/journals --out docs/benchmarks/tuning-finite
PowerGym-34Bus-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

# 123Bus: tuned, the best of its two studies of the same budget as PPO's (20 trials of 1e4 steps, validation
# days): trial 19 of the finite-horizon study, -16.086 (its first study's best, docs/benchmarks/tuning: -63.13).
# That study searched the discount over 0.8..0.9999 and the n-step return, with the day's end a terminal state
# and the hour in the observation (FiniteHorizon), docs/benchmarks/tuning-finite/intsac-PowerGym-123Bus-v0.yml:
#   python -m benchmarks.tune --envs PowerGym-123Bus-v0 --algos intsac ppo --trials 20 --timesteps 10000 \
#       --discount-range 0.8 0.9999 --params env_wrapper=sb3_intsac.wrappers.FiniteHorizon --workers 2 \
#       --storage-dir docs/benchmarks/tuning-finite/journals --out docs/benchmarks/tuning-finite
PowerGym-123Bus-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: 0.0009791919250886954
  buffer_size: 1000000
  train_freq: 5
  gradient_steps: 5
  learning_starts: 500
  tau: 0.07293288678329152
  n_steps: 1
  ent_coef: 0.027615139462613583
  gamma: 0.995164719629538
  batch_size: 256
  policy_kwargs: "dict(net_arch=[256, 256], gumbel_temperature=0.5572716906130033, gumbel_rao_samples=1)"

# 8500Node: not tuned (no study; so is ppo.yml's): SB3's SAC defaults (ent_coef 'auto': target_entropy_fraction
# of the maximal entropy) with a 1e5-step budget. 8573 observations: SB3's default buffer of 1e6 transitions
# would take 64 GiB (observations and next observations, float32); 1e5 (the whole budget) takes 6.4 GiB.
PowerGym-8500Node-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  buffer_size: 100000
