# SAC on SliderChainRandomPosition-v0 (task "random_position"), full observation.
SliderChainRandomPosition-v0:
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
  target_entropy: -3.0
  policy_kwargs: "dict(net_arch=[128, 128])"
