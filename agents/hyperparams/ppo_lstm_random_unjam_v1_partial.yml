# RecurrentPPO (sb3-contrib, MlpLstmPolicy) on SliderChainRandom-v1, partial observation: the
# LSTM carries what earlier half-cycles showed (the creep of a first swing) within an episode.
# Same rollout shape and exploration as the PPO files.
# Budget 4e4 transitions (v0: 1.5e5), to keep the v1 grid within its CPU budget.
SliderChainRandom-v1:
  n_envs: 16
  n_timesteps: !!float 4e4
  policy: 'MlpLstmPolicy'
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
  policy_kwargs: "dict(log_std_init=-3.5, ortho_init=True, lstm_hidden_size=64, n_lstm_layers=1, shared_lstm=False, enable_critic_lstm=True, net_arch=dict(pi=[64], vf=[64]))"
