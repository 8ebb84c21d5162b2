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
