# SAC on SliderChainRandom-v0 (task "random_unjam"), full observation, rl-baselines3-zoo style.
# One gradient step per transition (gradient_steps = n_envs with train_freq 1), as v0.
SliderChainRandom-v0:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 8
  ent_coef: 'auto'
  # as v0: SB3's default target entropy -1 keeps sigma ~ 0.09 in action units (1.4e-3 in 2A here),
  # several times the per-state spread of the cliff; -3 targets sigma ~ 0.012.
  target_entropy: -3.0
  policy_kwargs: "dict(net_arch=[128, 128])"
