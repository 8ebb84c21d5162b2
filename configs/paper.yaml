# The paper's exact learning settings (Sect. 3.2-3.4) for comparison: one env, minibatch 64,
# one update per env step, replay 1e6. Slow on purpose.
ddpg:
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  batch_size: 64
  replay_capacity: 1000000
  updates_per_step: 1
  warmup_steps: 64
  noise_mu: 0.3
  noise_beta: 0.5
  noise_sigma: 0.1
train:
  num_envs: 1
  total_env_steps: 60000
  steps_per_chunk: 100
  eval_episodes: 64
task:
  reset_phase_noise: 3.1416  # random CPG start phases: every episode differs
