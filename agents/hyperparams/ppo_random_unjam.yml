# PPO on SliderChainRandom-v0 (task "random_unjam": creep D = 10 with minimal heat, hidden
# context), full observation (tensions over fixed bounds, theta, phase, jump, progress).
# rl-baselines3-zoo style. Budget: see n_timesteps' comment (pilot runs, README).
# A contextual bandit again (one swing unjams ~every chain at its own ~1.36 x 2A*), but the right
# amplitude now moves with the hidden context over 0.0063-0.0150 in 2A (action -0.58 .. 0.0), so
# the policy has to read 2A* from the tensions: a wider network than v0's (128, 128).
# log_std_init = -3.5 as v0 (sigma 0.03 in action units, 4.5e-4 in 2A): the heat is a cliff in 2A.
SliderChainRandom-v0:
  n_envs: 16
  n_timesteps: !!float 1.5e5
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
  policy_kwargs: "dict(log_std_init=-3.5, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
