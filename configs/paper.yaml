# The paper's exact learning settings (Sect. 3.2-3.4) for comparison: one env, 0.1 s control steps,
# the eq. (11) reward, one critic, minibatch 64, one update per env step, replay 1e6, OU noise on
# the drive only (mu 0.3, beta 0.5, sigma 0.1), no anchor. Slow on purpose.
sim:
  ctrl_dt: 0.1
task:
  reward: eq11
ddpg:
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  batch_size: 64
  replay_capacity: 1000000
  updates_per_step: 1
  warmup_steps: 64
  anchor_weight: 0.0
  critics: 1
  critic_warmup_updates: 0
  noise_mu: 0.3
  noise_beta: 0.5
  noise_sigma: 0.1
  noise_sigma_other: 0.0
train:
  num_envs: 1
  total_env_steps: 60000
  steps_per_chunk: 100
  checkpoint_every: 10
  eval_episodes: 128
