"""Ground-to-mud terrain: per-env parameters, position-dependent contact properties, mud drag.

Mud is three pieces of physics (docs/terrain.md), each a function of where a robot part is:
  (a) Coulomb friction of each contact geom, blended from `ground_friction` to `mud_friction`;
  (b) soft contact: MuJoCo's direct solref (-stiffness, -damping) blended from firm to soft, which
      gives load-dependent sinkage;
  (c) a linear resistive force -B v on the parts inside the mud layer, anisotropic on body links
      (across the link > along it, as in resistive force theory) and isotropic on the feet
      (explicit, through xfrc_applied), plus the resistance to a limb sweeping its foot through
      the mud as extra limb-joint damping (implicit in the integrator, so stable when large).
The blend weight is a product of two sigmoids along +y, so every property is smooth in position.
All parameters are arrays in `TerrainParams` and may differ per env inside one jitted call.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from salamander_mjx.config import TerrainConfig

FIELDS = tuple(TerrainConfig.__dataclass_fields__)


@struct.dataclass
class TerrainParams:
    """Terrain parameters of one env (each a float32 scalar; [num_envs] when batched).

    Units as in `TerrainConfig` (m, -, 1/s^2, 1/s, N s/m).
    """

    mud_start: jax.Array
    mud_end: jax.Array
    transition_width: jax.Array
    ground_friction: jax.Array
    mud_friction: jax.Array
    ground_stiffness: jax.Array
    ground_damping: jax.Array
    mud_stiffness: jax.Array
    mud_damping: jax.Array
    mud_limb_damping: jax.Array
    mud_drag_normal: jax.Array
    mud_drag_tangential: jax.Array
    mud_drag_foot: jax.Array
    mud_depth: jax.Array

    @classmethod
    def from_config(cls, cfg: TerrainConfig) -> "TerrainParams":
        return cls(**{f: jnp.float32(getattr(cfg, f)) for f in FIELDS})

    def batched(self, n: int, **values) -> "TerrainParams":
        """Broadcast to [n] envs, replacing named fields by arrays [n] (or scalars)."""
        unknown = set(values) - set(FIELDS)
        if unknown:
            raise ValueError(f"unknown terrain parameter(s) {sorted(unknown)}; allowed: {', '.join(FIELDS)}")
        out = {}
        for f in FIELDS:
            v = jnp.asarray(values.get(f, getattr(self, f)), jnp.float32)
            if v.ndim > 1 or (v.ndim == 1 and v.shape[0] != n):
                raise ValueError(f"terrain parameter {f}: shape {v.shape}, expected () or ({n},)")
            out[f] = jnp.broadcast_to(v, (n,))
        return TerrainParams(**out)


def mud_weight(tp: TerrainParams, y: jax.Array) -> jax.Array:
    """How much of the mud's properties apply at course position y [m]: 0 ground, 1 mud."""
    w = tp.transition_width
    return jax.nn.sigmoid((y - tp.mud_start) / w) * jax.nn.sigmoid((tp.mud_end - y) / w)


def terrain_kind(tp: TerrainParams, y: jax.Array) -> jax.Array:
    """Terrain class under position y: 0 ground, 1 mud (int32)."""
    return (mud_weight(tp, y) > 0.5).astype(jnp.int32)


def contact_properties(tp: TerrainParams, y: jax.Array):
    """Friction [n, 3] and direct solref [n, 2] of contact geoms at positions y [n] (m)."""
    s = mud_weight(tp, y)
    mu = (1.0 - s) * tp.ground_friction + s * tp.mud_friction
    # Log-linear blend of stiffness and damping: they differ by orders of magnitude.
    k = jnp.exp((1.0 - s) * jnp.log(tp.ground_stiffness) + s * jnp.log(tp.mud_stiffness))
    b = jnp.exp(
        (1.0 - s) * jnp.log(jnp.maximum(tp.ground_damping, 1e-6))
        + s * jnp.log(jnp.maximum(tp.mud_damping, 1e-6))
    )
    friction = jnp.stack([mu, jnp.full_like(mu, 0.005), jnp.full_like(mu, 1e-4)], axis=-1)
    solref = jnp.stack([-k, -b], axis=-1)
    return friction, solref


def apply_to_model(model, tp: TerrainParams, idx, geom_xpos: jax.Array, foot_radius: float):
    """`model` with the terrain's position-dependent properties for this env's current pose.

    Sets (a) friction and (b) solref of the robot's contact geoms (they have priority over the
    floor, so these are the contacts' values) from where each geom is, and (c, implicit part)
    adds `mud_limb_damping` x immersion of the foot to each limb joint's damping, which the
    implicitfast integrator treats implicitly (stable for any value).
    Args:
      model: mjx.Model (unbatched; call inside vmap).
      tp: this env's terrain.
      idx: robot.Indices.
      geom_xpos: [ngeom, 3] geom positions (m).
      foot_radius: radius of the foot spheres (m).
    """
    g = idx.contact_geoms
    friction, solref = contact_properties(tp, geom_xpos[g, 1])
    w_foot = drag_weight(tp, geom_xpos[idx.foot_geoms], foot_radius)
    damping = model.dof_damping.at[idx.limb_dof].add(w_foot * tp.mud_limb_damping)
    return model.replace(
        geom_friction=model.geom_friction.at[g].set(friction),
        geom_solref=model.geom_solref.at[g].set(solref),
        dof_damping=damping,
    )


def point_velocity(
    cvel: jax.Array, subtree_com: jax.Array, bodies: np.ndarray, root: int, points: jax.Array
) -> jax.Array:
    """World linear velocity [n, 3] of points [n, 3] fixed to `bodies` [n] (MuJoCo c-frame)."""
    ang, lin = cvel[bodies, :3], cvel[bodies, 3:]
    return lin + jnp.cross(ang, points - subtree_com[root])


def drag_weight(tp: TerrainParams, pos: jax.Array, radius: jax.Array) -> jax.Array:
    """Mud drag weight [n] of parts at pos [n, 3] with lowest point pos_z - radius: mud region x
    immersion (smooth over 1 cm around the mud surface at z = mud_depth)."""
    immersed = jax.nn.sigmoid((tp.mud_depth - (pos[:, 2] - radius)) / 0.01)
    return mud_weight(tp, pos[:, 1]) * immersed


def mud_forces(tp: TerrainParams, data, idx, link_radius: float, foot_radius: float) -> jax.Array:
    """Mud resistive forces as `xfrc_applied` [nbody, 6] (force, torque about the body COM).

    Body links: F = -w (B_t v_t + B_n v_n + B_n v_z), with v_t along the link's long axis, v_n
    across it in the horizontal plane. Feet: F = -w B_foot v. w = `drag_weight` at the geom.
    Args:
      tp: this env's terrain.
      data: mjx.Data (or any object with geom_xpos, geom_xmat, cvel, subtree_com, xipos).
      idx: robot.Indices.
    """
    nbody = data.cvel.shape[0]
    belly, feet = idx.belly_geoms, idx.foot_geoms
    # Body links.
    p_b = data.geom_xpos[belly]
    v_b = point_velocity(data.cvel, data.subtree_com, idx.link_bodies, idx.root_body, p_b)
    axis = data.geom_xmat[belly][:, :, 2]  # capsule axis = the link's lateral direction (world)
    lateral = axis.at[:, 2].set(0.0)
    lateral = lateral / jnp.maximum(jnp.linalg.norm(lateral, axis=-1, keepdims=True), 1e-6)
    ez = jnp.array([0.0, 0.0, 1.0])
    along = jnp.cross(ez, lateral)  # the link's long axis in the horizontal plane
    vn = jnp.sum(v_b * lateral, -1, keepdims=True) * lateral
    vt = jnp.sum(v_b * along, -1, keepdims=True) * along
    vz = v_b[:, 2:3] * ez
    w_b = drag_weight(tp, p_b, link_radius)[:, None]
    f_b = -w_b * (tp.mud_drag_tangential * vt + tp.mud_drag_normal * (vn + vz))
    # Feet.
    p_f = data.geom_xpos[feet]
    v_f = point_velocity(data.cvel, data.subtree_com, idx.limb_bodies, idx.root_body, p_f)
    f_f = -drag_weight(tp, p_f, foot_radius)[:, None] * tp.mud_drag_foot * v_f
    bodies = np.concatenate([idx.link_bodies, idx.limb_bodies])
    pts = jnp.concatenate([p_b, p_f])
    forces = jnp.concatenate([f_b, f_f])
    torques = jnp.cross(pts - data.xipos[bodies], forces)
    xfrc = jnp.zeros((nbody, 6), forces.dtype)
    return xfrc.at[bodies, :3].add(forces).at[bodies, 3:].add(torques)
