# PowerGym 13Bus's entry before it was tuned: SB3's SAC defaults (ent_coef 'auto'), what docs/benchmarks/powergym
# ran. benchmarks.compare --entry reads it, to see what the start of the automatic temperature does there.
PowerGym-13Bus-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
