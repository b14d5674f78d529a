# PPO on SliderChainRandom-v1, partial observation (no context, no tensions): the env's own
# history of the last H = 8 jumps, theta / A_max, phase, progress (observation="partial"). That
# history is the "stacked history": stacking frames with VecFrameStack would only repeat the jumps
# already in it (theta, phase and progress of earlier steps add nothing an episode of 1-3
# half-cycles needs), and the evaluation's predict stays frame-for-frame.
# learning_rate, log_std_init, n_steps, ent_coef and the network: `slider-chain tune --algo ppo
# --task random_unjam_v1 --observation partial --trials 6 --timesteps 20000 --seed 0` (Optuna TPE;
# score = mean heat of the last evaluation on the monitoring entries, success < 99 % penalised):
# the best trial, 6.94e-3 against 7.62-8.59e-3 for the other five and 7.84-7.91e-3 for v0's
# partial-view settings (n_steps 64, log_std_init -3.5, no entropy bonus) after 4e4 steps. The
# study: agents/results/tune_ppo_random_unjam_v1_partial.json.
# Budget 4e4 transitions (v0: 1.5e5), to keep the v1 grid within its CPU budget.
SliderChainRandom-v1:
  n_envs: 16
  n_timesteps: !!float 4e4
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  env_kwargs:
    observation: partial
  n_steps: 128
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 2.418e-4
  clip_range: 0.2
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.417, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
