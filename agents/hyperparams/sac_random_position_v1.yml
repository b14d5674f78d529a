# SAC on SliderChainRandomPosition-v1 (task "random_position_v1"), full observation: the v0 file's
# settings (not re-tuned on v1: the tuning budget went to the unjam task). Budget 5e4 transitions,
# half of v0's, to keep the v1 grid within its CPU budget (see the docs' results page).
SliderChainRandomPosition-v1:
  n_envs: 8
  n_timesteps: !!float 5e4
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
