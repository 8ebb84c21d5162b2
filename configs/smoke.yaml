# Tiny configuration for tests and notebooks: 4 envs, 6 chunks of 4 steps, a few seconds of CPU.
# Everything not named here is the default (salamander_mjx/config.py), except the physics backend:
# MJX, the differentiable reference the tests check the default C backend against.
sim:
  backend: mjx
  ctrl_dt: 0.02
task:
  episode_length_s: 0.2
ddpg:
  gamma: 0.99
  tau: 0.001
  batch_size: 32
  replay_capacity: 2000
  updates_per_step: 1
  warmup_steps: 2
  critics: 1
  critic_warmup_updates: 2  # the actor starts learning mid-run: resume tests cover both phases
  noise_mu: 0.3
  noise_beta: 0.5
  noise_sigma_other: 0.0
train:
  num_envs: 4
  total_env_steps: 96
  steps_per_chunk: 4
  checkpoint_every: 2
  pretrain_samples: 128
  pretrain_epochs: 2
  pretrain_batch: 32
  eval_episodes: 2
  curve_every: 3
  curve_episodes: 2
