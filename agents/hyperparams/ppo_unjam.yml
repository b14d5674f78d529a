# PPO on SliderChain-v0 (task "unjam"), rl-baselines3-zoo style.
# Episodes last ~1 half-cycle (one swing of 2A ~ 0.01 creeps past D = 10): effectively a
# contextual bandit over the jammed start states, so short rollouts and a small network suffice.
# log_std_init = -3.5: initial exploration sigma ~ 0.03 in action units (~ 3e-4 in 2A). The
# heat is a cliff in 2A (a swing just too small needs a second swing, +70 % heat), so a wide
# Gaussian pushes the mean far above the cliff: with -2 (sigma ~ 1.4e-3 in 2A) seed 1 sat
# at heat 0.0094-0.0097 on the eval bank from 5k to 50k steps (~7 % above the best fixed 2A);
# with -3.5 the same budget reached 0.00908 (0.7 % above it; seed 1).
SliderChain-v0:
  n_envs: 16
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 64            # x 16 envs = 1024 transitions per update
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-3.5, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
