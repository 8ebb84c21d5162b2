# Tiny configuration for tests: a few envs, a few chunks, small networks' workload.
sim:
  ctrl_dt: 0.02
task:
  reset_phase_noise: 3.1416  # random CPG start phases: every episode differs
  episode_length_s: 0.2
  reward: progress
ddpg:
  batch_size: 32
  replay_capacity: 2000
  updates_per_step: 1
  warmup_steps: 2
  n_step: 3
  critic_warmup_updates: 2  # the actor starts learning mid-run: resume tests cover both phases
  policy_delay: 2           # and the delayed (TD3) actor and target updates
  anchor_weight: 0.25
train:
  num_envs: 4
  total_env_steps: 96
  steps_per_chunk: 4
  checkpoint_every: 2
  pretrain_samples: 128
  pretrain_epochs: 2
  pretrain_batch: 32
  eval_episodes: 2
