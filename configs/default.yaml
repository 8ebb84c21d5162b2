# Default configuration: the paper's course (firm ground, mud from 2 m, target 4 m ahead).
# Every field and its allowed values: salamander_mjx/config.py (or docs/*.md).
sim:
  sim_dt: 0.005
  ctrl_dt: 0.1
  iterations: 2
  ls_iterations: 4
terrain:
  mud_start: 2.0
  mud_end: 6.0
  mud_friction: 0.3
task:
  reset_phase_noise: 3.1416  # random CPG start phases: every episode differs
  target_distance: 4.0
  episode_length_s: 60.0
