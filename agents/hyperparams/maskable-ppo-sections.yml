# MaskablePPO with the per-section policy (agents/section_policy.py: one network shared by every
# section), keyed by env id like maskable-ppo.yml; pass it with
#   tunnelgym train --algo maskable-ppo --hyperparams agents/hyperparams/maskable-ppo-sections.yml ...
# Differences from maskable-ppo.yml and why:
#   policy: SectionPolicy   the shared per-section networks (weights independent of the line length)
#   net_arch pi/vf [64, 64] per section (12 sections of the standard env share them)
#   normalize.norm_obs false  per-dimension statistics would give every section its own scale and
#                             undo the sharing; the env's features are already of order one
#   learning_rate lin_1e-4, ent_coef 0, clip_range 0.1, n_epochs 5: the rates that keep a cloned
#                             policy (--pretrain) from being undone by the first updates (README,
#                             "Shipped results")
default: &default
  policy: SectionPolicy
  n_envs: 8
  n_timesteps: 500000
  n_steps: 256
  batch_size: 256
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: lin_1.0e-4
  normalize: {norm_obs: false, norm_reward: true, gamma: 0.99}
  policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, activation_fn: tanh}

tunnelgym/TunnelMaintenanceSmall-v1:
  <<: *default

tunnelgym/TunnelMaintenance-v1:
  <<: *default
  n_timesteps: 1000000

tunnelgym/TunnelMaintenanceLarge-v1:
  <<: *default
  n_timesteps: 2000000
  batch_size: 512
