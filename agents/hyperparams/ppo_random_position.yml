# PPO on SliderChainRandomPosition-v0 (task "random_position": land in 20 +- 1 with minimal heat,
# hidden context), full observation; rl-baselines3-zoo style. Episodes of 1 .. ~5 half-cycles.
# log_std_init = -2 as v0's position file (with -1 the deterministic policy drifted into
# sub-threshold swings there).
SliderChainRandomPosition-v0:
  n_envs: 16
  n_timesteps: !!float 1.5e5
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 128           # x 16 envs = 2048 transitions per update
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.0, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
