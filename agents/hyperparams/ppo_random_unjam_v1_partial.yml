# PPO on SliderChainRandom-v1, partial observation (no context, no tensions): the env's own
# history of the last H = 8 jumps, theta / A_max, phase, progress (observation="partial"). That
# history is the "stacked history": stacking frames with VecFrameStack would only repeat the jumps
# already in it (theta, phase and progress of earlier steps add nothing an episode of 1-3
# half-cycles needs), and the evaluation's predict stays frame-for-frame.
# Budget 4e4 transitions (v0: 1.5e5), to keep the v1 grid within its CPU budget.
SliderChainRandom-v1:
  n_envs: 16
  n_timesteps: !!float 4e4
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  env_kwargs:
    observation: partial
  n_steps: 64
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-3.5, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
