"""Per-robot constants: MJCF names, link layout and index tables shared by every module."""

N_LINKS = 7
"""Body links, head (0) to tail (6)."""
N_BODY_JOINTS = 6
"""Yaw hinges between consecutive links; joint k joins link k and link k+1."""
N_LIMBS = 4
LIMB_NAMES = ("limb_lf", "limb_rf", "limb_lh", "limb_rh")
"""Left fore, right fore, left hind, right hind: the order of the limb oscillators 17-20."""
BODY_JOINT_NAMES = tuple(f"body_joint_{k + 1}" for k in range(N_BODY_JOINTS))
LIMB_JOINT_NAMES = tuple(f"{n}_joint" for n in LIMB_NAMES)
LINK_NAMES = tuple(f"link_{k + 1}" for k in range(N_LINKS))
BELLY_GEOM_NAMES = tuple(f"belly_{k + 1}" for k in range(N_LINKS))
FOOT_GEOM_NAMES = tuple(f"{n}_foot" for n in LIMB_NAMES)
FLOOR_GEOM_NAME = "floor"
SHOULDER_LINK = 1
"""Index of the shoulder girdle link (fore limbs attach here)."""
HIP_LINK = 4
"""Index of the hip girdle link (hind limbs attach here)."""
LIMB_PARENT = (SHOULDER_LINK, SHOULDER_LINK, HIP_LINK, HIP_LINK)
LIMB_SIDE = (-1.0, 1.0, -1.0, 1.0)
"""Lateral side of each limb: x < 0 is the robot's left when it faces +y."""

TOTAL_LENGTH = 1.35
"""Robot length head to tail [m] (paper, Sect. 4)."""
LINK_LENGTH = TOTAL_LENGTH / N_LINKS
LINK_HALF_WIDTH = 0.05
LINK_HALF_HEIGHT = 0.03
FOOT_RADIUS = 0.02
LIMB_RADIUS = 0.012
LIMB_OFFSET = 0.06
"""Lateral strut from the side of the girdle link to the limb axis [m]: widens the stance."""
SOLIMP_DMAX = 0.95
"""Largest impedance d of the robot's contacts (solimp 0.9 0.95 0.001, MuJoCo's default)."""

MUD_STATE_SIZE = 8  # mjx.Data.userdata per env: the mud under each foot (terrain.MUD_STATE_SIZE)

TERRAIN_KINDS = ("ground", "mud", "edge")
"""Terrain kinds the observation's one-hot can name (`task.terrain_kinds` picks them, in slot order;
3 slots, as the paper's state): ground (firm ground: wherever no later kind holds), mud (the mud's
blend weight s(y) above 0.5), edge (inside either ground-to-mud ramp, 0 < s(y) < 1)."""
TERRAIN_SLOTS = 3
"""Slots of the observation's terrain one-hot (the paper's 7-d state: 3 + x, y, vx, vy)."""
