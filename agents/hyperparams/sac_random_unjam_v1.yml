# SAC on SliderChainRandom-v1 (task "random_unjam_v1"), full observation, rl-baselines3-zoo style.
# One gradient step per transition (gradient_steps = n_envs with train_freq 1), as v0.
# learning_rate, target_entropy, batch_size, gamma and the network: `slider-chain tune --algo sac
# --task random_unjam_v1 --trials 6 --timesteps 20000 --seed 0` (Optuna TPE; score = mean heat of
# the last evaluation, success < 99 % penalised). The cheapest trial within 1 % of the best score
# is taken (trial 2: 6.40e-3 in 463 s against the best's 6.36e-3 in 803 s with [256, 256]).
# The study: agents/results/tune_sac_random_unjam_v1.json.
# Budget 3e4 transitions: a pilot's evaluation heat was flat from 2e4 on (6.47e-3 -> 6.41e-3).
SliderChainRandom-v1:
  n_envs: 8
  n_timesteps: !!float 3e4
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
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
