# SAC on SliderChain-v0 (task "unjam"), rl-baselines3-zoo style.
# One gradient step per transition (gradient_steps = n_envs with train_freq 1).
SliderChain-v0:
  n_envs: 8
  n_timesteps: !!float 4e4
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
  # SB3's default target entropy -dim(A) = -1 keeps the squashed Gaussian at sigma ~ 0.09 in
  # action units (~ 9e-4 in 2A), several times the width that matters here (the per-state spread
  # of the unjam cliff, std 2.5e-4 in 2A; the position window, +-2.7e-4 in 2A for one swing), so
  # the mean sits far on the safe side of it. -3 targets sigma ~ 0.012 (~ 1.2e-4 in 2A).
  target_entropy: -3.0
  policy_kwargs: "dict(net_arch=[64, 64])"   # small: the saved model (with optimiser states) stays ~0.3 MB
