# intsac on 34Bus with SB3's defaults: the entry of sb3_intsac/hyperparams/intsac.yml at aa7426a, before any study
PowerGym-34Bus-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
