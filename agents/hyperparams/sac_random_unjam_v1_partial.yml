# SAC on SliderChainRandom-v1, partial observation (the last H = 8 jumps, theta / A_max, phase,
# progress: the same for every episode at reset), with the full view's tuned settings
# (sac_random_unjam_v1.yml), not tuned again. Beside PPO on the same view: an off-policy
# learner's critic fits the return over the swings it tried, so its mean action follows the
# critic's optimum (added when PPO with v0's settings settled on a larger swing, +10.5 % heat).
SliderChainRandom-v1:
  n_envs: 8
  n_timesteps: !!float 3e4
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  env_kwargs:
    observation: partial
  learning_rate: !!float 9.52e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.9
  train_freq: 1
  gradient_steps: 8
  ent_coef: 'auto'
  target_entropy: -2.0
  policy_kwargs: "dict(net_arch=[64, 64])"
