# Mud course v2 (the default until 625c744, 2026-12-21; docs/terrain.md, "Course v2"): unyielding sticky clay.
# Bellies and feet stand on a firm bottom 10 cm down, a viscous drag of 8000 N s/m per fully immersed
# foot, mud friction 0.3, no servo speed limit, the explosion guard at 3 m/s. Its drive preference in
# mud exists only at the 6 N m limb torque limit (issue 16: with 12 N m the ground drive is fastest).
terrain:
  mud_friction: 0.3
  mud_depth: 0.10
  mud_foot_depth_intact: 0.10
  mud_foot_depth_liquid: 0.10
  mud_support_exponent: 1.0
  mud_critical_speed: 0.3
  mud_breakdown_exponent: 10.0
  mud_heal_time: 0.05
  mud_drag_foot: 8000.0
robot:
  servo_rated_speed: 0.0
  servo_no_load_speed: 0.0
task:
  max_girdle_speed: 3.0
# The learner as v2's results were measured (before 2026-12-22): the anchor held the drive in mud too.
ddpg:
  anchor_drive_mud_factor: 1.0
