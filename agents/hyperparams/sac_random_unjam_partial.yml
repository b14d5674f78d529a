# SAC on SliderChainRandom-v0, partial observation (no context, no tensions: the env's history of
# the last H = 8 jumps, theta / A_max, phase, progress), otherwise as sac_random_unjam.yml. Beside
# the PPO-with-history and RecurrentPPO partial-observation agents: SAC is the algorithm that
# learns the full-observation map here, and PPO's partial runs settle on one safe swing; it shows
# what an off-policy learner makes of the same inputs.
SliderChainRandom-v0:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  env_kwargs:
    observation: partial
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
