# Mud course v3 candidate (issue 30): yielding, thixotropic mud. A foot finds support at
# mud_foot_depth_intact while the mud under it is intact and sinks towards mud_foot_depth_liquid
# (below a foot's reach) as the mud liquefies under a fast foot; the bellies rest near the surface.
# Under measurement, not the default yet (docs/terrain.md, "Mud v3 candidate").
terrain:
  mud_depth: 0.01
  mud_friction: 1.0
  mud_foot_depth_intact: 0.03
  mud_foot_depth_liquid: 0.25
  mud_support_exponent: 3
  mud_critical_speed: 0.55  # 0.45 under implicitfast; re-tuned for Euler (docs/terrain.md)
  mud_breakdown_exponent: 20
  mud_heal_time: 0.05
  mud_drag_foot: 2
robot:
  # A servo cannot drive its joint faster than 16 rad/s (full torque up to 8 rad/s, `servo.py`):
  # the gaits of the band and Table 1 stay below 11 rad/s and never meet the envelope; random
  # gaits without it whipped links to 50-60 rad/s on the servos' work (docs/model.md).
  servo_rated_speed: 8
  servo_no_load_speed: 16
task:
  # The guard is for numerical explosions (measured under implicitfast: a girdle thrown 16 m in
  # 1 s). Under Euler, with the servo speed limit, 256 random gaits x 60 s with the guards off stay
  # finite and their girdles peak at 4.45 m/s on the servos' own work (docs/terrain.md).
  max_girdle_speed: 8.0
