# Default configuration: the paper's course (firm ground, mud from 2 m, target 4 m ahead) and the
# learner settings that measured best on it (docs/learning.md says what differs from the paper
# and why; configs/paper.yaml keeps the paper's own learning settings).
# Every field and its allowed values: salamander_mjx/config.py (or docs/*.md).
sim:
  sim_dt: 0.005
  ctrl_dt: 1.0             # one control step ~ one gait cycle: the policy changes the gait once a second
  iterations: 2
  ls_iterations: 4
terrain:
  mud_start: 2.0
  mud_end: 6.0
  mud_friction: 0.3
task:
  reset_phase_noise: 3.1416  # random CPG start phases: every episode differs
  target_distance: 4.0
  course_half_width: 2.5
  episode_length_s: 60.0
  reward: progress         # (dy - d|x|)/dt; the paper's eq. (11) is task.reward=eq11
ddpg:
  gamma: 0.9               # a 10 s horizon at 1 s steps
  critics: 2               # clipped double-Q (TD3's critic pair): 0.30 vs 0.23 success with the slow noise below
  tau: 0.005
  batch_size: 256
  updates_per_step: 256    # the critic is update-limited: success 0.64 vs 0.30 at 128 (runs K2, I); 91-101 env steps/s
  critic_warmup_updates: 2560  # the first 10 env steps train only the critic
  anchor_weight: 0.25      # pull towards the pre-trained actor (0: plain DDPG)
  noise_mu: 0.0
  noise_beta: 0.02         # slow OU noise (50 s correlation): a gait is held long enough for its 1 s reward to show it
  noise_sigma: 0.1         # on the drive, as in the paper
  noise_sigma_other: 0.02  # on the other 25 normalized actions (stationary sd 0.14)
train:
  num_envs: 1024
  total_env_steps: 81920   # 80 batched steps of 1 s: ~80 s of simulated time per salamander
  steps_per_chunk: 20
