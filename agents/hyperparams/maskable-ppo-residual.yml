# MaskablePPO with the residual policy (agents/residual_policy.py: logits = MLP(s) + c * onehot(teacher's
# action), so the untrained deterministic policy is the teacher), keyed by env id like maskable-ppo.yml;
#   tunnelgym train --algo maskable-ppo --hyperparams agents/hyperparams/maskable-ppo-residual.yml ...
# Differences from maskable-ppo.yml and why:
#   policy: ResidualPolicy, policy_kwargs.teacher  the heuristic the learnt policy is measured against:
#                             the shipped tuned heuristic with the lowest validation cost for the id
#                             (results/v1/tuning, docs/results.md), prior_logit 3
#                             (the teacher's choice keeps 87-91 % of each component's probability at the start)
#   normalize.norm_obs false  the teacher reads the env's own observation (features of order one)
#   learning_rate lin_3e-4, n_epochs 10, clip_range 0.2 (maskable-ppo.yml's), ent_coef 0 (sampling
#                             around the teacher explores): measured on the standard env (README, "Shipped
#                             results"), prior_logit 4 with lin_1e-4 / 5 epochs / clip 0.1 never moved the
#                             deterministic policy off the teacher in 200k steps; prior_logit 2 drifted far
#                             from it and cost more
#   critic_warmup_steps 50000 only the critic learns for the first 50k steps (the shipped standard-env policy's
#                             recipe; its critic judges the teacher's own behaviour when the actor starts)
default: &default
  policy: ResidualPolicy
  critic_warmup_steps: 50000
  n_envs: 8
  n_timesteps: 500000
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: lin_3.0e-4
  normalize: {norm_obs: false, norm_reward: true, gamma: 0.99}
  policy_kwargs: {net_arch: [128, 128], activation_fn: tanh, teacher: practice-rules, prior_logit: 3.0}

tunnelgym/TunnelMaintenanceSmall-v1:
  <<: *default
  policy_kwargs: {net_arch: [128, 128], activation_fn: tanh, teacher: tuned-threshold-maintenance-small, prior_logit: 3.0}

tunnelgym/TunnelMaintenance-v1:
  <<: *default
  n_timesteps: 1000000
  policy_kwargs: {net_arch: [256, 256], activation_fn: tanh, teacher: tuned-practice-rules-standard, prior_logit: 3.0}

tunnelgym/TunnelMaintenanceLarge-v1:
  <<: *default
  n_timesteps: 2000000
  batch_size: 512
  policy_kwargs: {net_arch: [512, 256], activation_fn: tanh, teacher: tuned-practice-rules-large, prior_logit: 3.0}
