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

# rl_zoo3 ppo.yml's classic-control entries (Discrete actions, nothing removed); their budgets are rl_zoo3's,
# benchmarks.compare --preset classic runs them at rl_zoo3's DQN budgets (5e4 CartPole, 1e5 the others)
CartPole-v1:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 32
  batch_size: 256
  gae_lambda: 0.8
  gamma: 0.98
  n_epochs: 20
  ent_coef: 0.0
  learning_rate: lin_0.001
  clip_range: lin_0.2

Acrobot-v1:
  normalize: true
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 256
  gae_lambda: 0.94
  gamma: 0.99
  n_epochs: 4
  ent_coef: 0.0

LunarLander-v3:
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 1024
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01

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
# discretize; one episode is one day of 24 steps. Upstream PowerGym (siemens/powergym) ships no training
# script or hyperparameters.
# 13Bus: tuned, the best of its two studies of the same budget as intsac's (20 trials of 1e4 steps, validation
# days): trial 12 of the finite-horizon study, -4.973 (its first study's best, trial 12 of docs/benchmarks/tuning
# with the command below, -5.341, was 34Bus's until issue 43). The finite-horizon study searched the discount over
# 0.8..0.9999, with the day's end a terminal state and the hour in the observation (FiniteHorizon),
# docs/benchmarks/tuning-finite/ppo-PowerGym-13Bus-v0.yml:
#   python -m benchmarks.tune --envs PowerGym-13Bus-v0 --algos intsac ppo --trials 20 --timesteps 10000 \
#       --discount-range 0.8 0.9999 --params env_wrapper=sb3_intsac.wrappers.FiniteHorizon --workers 1 \
#       --storage-dir docs/benchmarks/tuning-finite/journals --out docs/benchmarks/tuning-finite
# Scored again at 1e5 steps on the validation days with the two best trials of each study (both learners
# alike, docs/benchmarks/powergym-13bus-rescore), it is still the best: -5.23 (intsac.yml's 13Bus entry changed).
# The trial's batch_size of 8 divides its rollout of n_steps 256.
PowerGym-13Bus-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  n_steps: 256
  batch_size: 8
  n_epochs: 10
  gamma: 0.8852638609512825
  gae_lambda: 0.9977729874898156
  learning_rate: 0.00012279591027015524
  ent_coef: 1.056053362224332e-05
  clip_range: 0.3
  max_grad_norm: 0.745269693854206
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ReLU)"

# 34Bus: SB3's defaults, chosen at 1e5 steps on the validation days among four entries, as intsac.yml's 34Bus
# entry is (issue 43: the same procedure as 13Bus and 123Bus): the finite-horizon study's two best trials
# (docs/benchmarks/tuning-finite, ppo-PowerGym-34Bus-v0.yml: trial 12, -17.544 at 1e4 steps; -trial7.yml),
# the entry it had until then (13Bus's first-study best) and SB3's defaults, one seed each at 1e5 steps:
# -25.69, -28.37, -14.50 and -6.53 (docs/benchmarks/powergym-34bus-rescore, the commands in
# docs/benchmarks/powergym-notes.md#34bus-the-same-rescoring):
#   python -m benchmarks.tune --envs PowerGym-34Bus-v0 --algos ppo --trials 20 --timesteps 10000 \
#       --discount-range 0.8 0.9999 --params env_wrapper=sb3_intsac.wrappers.FiniteHorizon --workers 1 --top 2 \
#       --storage-dir docs/benchmarks/tuning-finite/journals --out docs/benchmarks/tuning-finite
PowerGym-34Bus-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

# 123Bus: tuned, the best of its two studies of the same budget as intsac's (20 trials of 1e4 steps, validation
# days): trial 13 of the finite-horizon study, -8.066 (its first study's best,
# trial 5 of docs/benchmarks/tuning with the command above: -12.061).
# That study searched the discount over 0.8..0.9999, with the day's end a terminal state and the hour in the
# observation (FiniteHorizon), docs/benchmarks/tuning-finite/ppo-PowerGym-123Bus-v0.yml:
#   python -m benchmarks.tune --envs PowerGym-123Bus-v0 --algos intsac ppo --trials 20 --timesteps 10000 \
#       --discount-range 0.8 0.9999 --params env_wrapper=sb3_intsac.wrappers.FiniteHorizon --workers 2 \
#       --storage-dir docs/benchmarks/tuning-finite/journals --out docs/benchmarks/tuning-finite
# As for 13Bus, the trial's batch_size of 64 is more than a rollout of n_steps 32: batch_size 32 is the same update.
PowerGym-123Bus-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  env_wrapper: sb3_intsac.wrappers.FiniteHorizon
  n_steps: 32
  batch_size: 32
  n_epochs: 5
  gamma: 0.8477759546811287
  gae_lambda: 0.9996009894629158
  learning_rate: 8.213077198009377e-05
  ent_coef: 0.0003446257349036663
  clip_range: 0.4
  max_grad_norm: 1.6074622028494616
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.Tanh)"

# Not tuned: SB3's PPO defaults with a 1e5-step budget, the same budget as intsac.yml.
PowerGym-8500Node-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
