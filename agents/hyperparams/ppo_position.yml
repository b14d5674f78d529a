# PPO on SliderChainPosition-v0 (task "position"), rl-baselines3-zoo style.
# Episodes last 1 .. ~5 half-cycles (one big swing, then small corrections); success is worth
# ~20 reward units, heat ~1 unit per swing of 0.01. log_std_init = -2 (sigma ~ 0.0014 in 2A):
# with -1 (sigma ~ 0.0037 in 2A, six times the width of the landing range of a swing) the
# deterministic policy drifted into sub-threshold swings that never creep (truncated episodes).
SliderChainPosition-v0:
  n_envs: 16
  n_timesteps: !!float 3e5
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
  policy_kwargs: "dict(log_std_init=-2.0, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
