# MaskablePPO hyperparameters keyed by env id (rl-baselines3-zoo style; read by agents.training).
# Keys are MaskablePPO / PPO constructor arguments, plus:
#   n_envs       vectorised envs (overridden by --n-envs)
#   n_timesteps  default budget (overridden by --timesteps)
#   normalize    VecNormalize of observations and rewards (true/false, or a mapping of its kwargs)
#   policy_kwargs  net_arch (list or {pi: [...], vf: [...]}), activation_fn (tanh, relu, elu, ...)
#   learning_rate  a number or "lin_<number>" (linear decay to 0 over the run)
#   critic_warmup_steps  env steps during which only the critic learns (the actor frozen; default 0)
# Starting points: the zoo's PPO defaults for small MLP control tasks (n_steps * n_envs = 2048
# transitions per update, gamma 0.99 for a 120-month episode, gae 0.95, clip 0.2), with a wider
# net for the 37- to 361-dimensional observations and ent_coef 0.01 against early collapse onto
# "do nothing".
default: &default
  policy: MlpPolicy
  n_envs: 8
  n_timesteps: 500000
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: lin_3.0e-4
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, gamma: 0.99}
  policy_kwargs: {net_arch: [128, 128], activation_fn: tanh}

tunnelgym/TunnelMaintenanceSmall-v1:
  <<: *default

tunnelgym/TunnelMaintenance-v1:
  <<: *default
  n_timesteps: 1000000
  policy_kwargs: {net_arch: [256, 256], activation_fn: tanh}

tunnelgym/TunnelMaintenanceLarge-v1:
  <<: *default
  n_timesteps: 2000000
  batch_size: 512
  policy_kwargs: {net_arch: [512, 256], activation_fn: tanh}
