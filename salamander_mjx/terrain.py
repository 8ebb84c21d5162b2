"""Ground-to-mud terrain: per-env parameters, position-dependent contacts, mud forces on the robot.

The course is the plane z = 0 (the mud surface); mud covers mud_start <= y <= mud_end. Mud is
three pieces of physics (docs/terrain.md), each a smooth function of where a robot part is:
  (a) friction: each contact geom's Coulomb friction, blended from `ground_friction` to
      `mud_friction` (the friction of the firm bottom under the mud);
  (b) sinkage: the firm bottom lies `mud_depth` below the surface. Each contact geom carries a
      negative contact margin -mud_depth x s(y) (MuJoCo adds the two geoms' margins; MJX and C
      agree), so a part in the mud sinks to the bottom and stands on it with the same critically
      damped contact as on firm ground: no soft spring stores energy, and a part walking out
      climbs a ramp as wide as the ground-to-mud transition;
  (c) resistance: a viscous force -D v on every part below the surface, proportional to how
      deep it is immersed (resistive-force-theory style: a foot sweeping back through the mud
      pushes the robot forwards, a faster limb meets more resistance). Feet are isotropic, body
      links anisotropic (across a link > along it). The forces act on the parts from outside
      (summed into the generalized force `qfrc_applied` = sum_i J_i^T F_i) and are the
      backward-Euler drag law over one step, so they are stable for any D at the step h.
The blend weight s(y) is a product of two smooth ramps along +y with compact support (`mud_weight`:
exactly 0 on firm ground away from the mud). All parameters are arrays in
`TerrainParams` and may differ per env inside one jitted call.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from mujoco import mjx

from salamander_mjx.config import TerrainConfig
from salamander_mjx import constants as C
from salamander_mjx.constants import SOLIMP_DMAX, TERRAIN_KINDS

FIELDS = tuple(TerrainConfig.__dataclass_fields__)
BUILD_TIME_FIELDS = ("contact_stiffness", "contact_damping")
"""Terrain fields read when the model is built (the contacts' solref): set them in the config;
per-env values of them (a sweep, `batched`) are refused, since they would change nothing."""
PER_ENV_FIELDS = tuple(f for f in FIELDS if f not in BUILD_TIME_FIELDS)
DEPTH_FIELDS = ("mud_depth", "mud_foot_depth_intact", "mud_foot_depth_liquid")
"""The support depths in mud (bellies, feet in intact and in liquefied mud): one value for all three
is course v2's unyielding mud of that depth."""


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
    contact_stiffness: jax.Array
    contact_damping: jax.Array
    mud_depth: jax.Array
    mud_foot_depth_intact: jax.Array
    mud_foot_depth_liquid: jax.Array
    mud_support_exponent: jax.Array
    mud_critical_speed: jax.Array
    mud_breakdown_exponent: jax.Array
    mud_heal_time: jax.Array
    mud_drag_foot: jax.Array
    mud_drag_normal: jax.Array
    mud_drag_tangential: jax.Array

    @classmethod
    def from_config(cls, cfg: TerrainConfig) -> "TerrainParams":
        return cls(**{f: jnp.float32(getattr(cfg, f)) for f in FIELDS})

    def batched(self, n: int, **values) -> "TerrainParams":
        """Broadcast to [n] envs, replacing named fields by arrays [n] (or scalars)."""
        unknown = set(values) - set(FIELDS)
        if unknown:
            raise ValueError(
                f"unknown terrain parameter(s) {sorted(unknown)}; allowed: {', '.join(PER_ENV_FIELDS)}"
            )
        check_per_env(values)
        out = {}
        for f in FIELDS:
            v = jnp.asarray(values.get(f, getattr(self, f)), jnp.float32)
            if v.ndim > 1 or (v.ndim == 1 and v.shape[0] != n):
                raise ValueError(f"terrain parameter {f}: shape {v.shape}, expected () or ({n},)")
            out[f] = jnp.broadcast_to(v, (n,))
        return TerrainParams(**out)


def check_per_env(names) -> None:
    """Refuse build-time terrain fields given per env (ValueError naming the field and the way)."""
    fixed = [n for n in names if n in BUILD_TIME_FIELDS]
    if fixed:
        raise ValueError(
            f"terrain parameter {fixed[0]} is read when the model is built (the contacts' solref), not "
            f"per env: set terrain.{fixed[0]}=... in the config instead; per-env parameters: "
            f"{', '.join(PER_ENV_FIELDS)}"
        )


def max_stable_damping(sim_dt: float, dmax: float = SOLIMP_DMAX) -> float:
    """Largest contact damping b [1/s] that does not over-correct a contact velocity in one step.

    With impedance d the constraint accelerates a contact by d (-b v - k r); one step of h then
    changes v by -h d b v, which reverses the contact velocity (a rebound from damping alone) once
    h d b > 1. MuJoCo's recommendation timeconst >= 2 h is the same bound, b <= 1 / (h dmax).
    """
    return 1.0 / (sim_dt * dmax)


RAMP_WIDTHS = 7.5
"""The ground-to-mud ramp spans RAMP_WIDTHS x `transition_width` (centred on the edge): the
quintic ramp's steepest slope, 15 / (8 x 7.5 w) = 1 / (4 w), is that of a logistic of scale w."""


def edge_ramp(x: jax.Array) -> jax.Array:
    """Quintic smootherstep of x [-]: 0 for x <= 0, 1 for x >= 1, 6x^5 - 15x^4 + 10x^3 between
    (C2: value, slope and curvature continuous; exactly 0 and 1 outside the ramp)."""
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def mud_weight(tp: TerrainParams, y: jax.Array) -> jax.Array:
    """How much of the mud's properties apply at course position y [m]: 0 ground, 1 mud.

    A product of two quintic ramps (`edge_ramp`), each RAMP_WIDTHS x `transition_width` wide and
    centred on `mud_start` and `mud_end` (0.5 there), with compact support: exactly 0 farther than
    3.75 w outside the mud and exactly 1 farther than that inside it, so a property of mud the robot
    has not reached cannot change its motion by a single bit (a logistic blend never reaches 0:
    its 1e-9 of mud margin and drag on firm ground moved PAPER_GROUND's progress)."""
    span = RAMP_WIDTHS * tp.transition_width
    return edge_ramp((y - tp.mud_start) / span + 0.5) * edge_ramp((tp.mud_end - y) / span + 0.5)


KIND_REGIONS = {
    "mud": lambda s: s > 0.5,
    "edge": lambda s: (s > 0.0) & (s < 1.0),
}
"""Where each terrain kind past firm ground holds, from the mud's blend weight s(y) (`mud_weight`);
ground holds everywhere (`constants.TERRAIN_KINDS` documents each)."""
assert set(KIND_REGIONS) == set(TERRAIN_KINDS[1:]), "constants.TERRAIN_KINDS and KIND_REGIONS disagree"


def terrain_kind(tp: TerrainParams, y: jax.Array, kinds=("ground", "mud")) -> jax.Array:
    """Terrain kind under position y [m] (int32): the index in `kinds` of the last kind whose region
    holds there (`KIND_REGIONS`; kinds[0] is ground, which holds everywhere). With the default
    (ground, mud): 0 ground, 1 mud."""
    s = mud_weight(tp, y)
    kind = jnp.zeros(jnp.shape(s), jnp.int32)
    for i, name in enumerate(kinds[1:], 1):
        kind = jnp.where(KIND_REGIONS[name](s), jnp.int32(i), kind)
    return kind


def contact_properties(tp: TerrainParams, y: jax.Array, depth: jax.Array | None = None):
    """Friction [n, 3] and contact margin [n] (m, <= 0) of contact geoms at positions y [n] (m).

    The margin -depth s(y) lowers the surface that carries a geom to where the mud supports it:
    `depth` [n] (m) per geom, default `mud_depth` (a belly's; the robot's feet have their own,
    `contact_depths`)."""
    s = mud_weight(tp, y)
    mu = (1.0 - s) * tp.ground_friction + s * tp.mud_friction
    friction = jnp.stack([mu, jnp.full_like(mu, 0.005), jnp.full_like(mu, 1e-4)], axis=-1)
    return friction, -(tp.mud_depth if depth is None else depth) * s


def contact_depths(tp: TerrainParams, idx, userdata: jax.Array) -> jax.Array:
    """Support depth [n_contact] (m) of the robot's contact geoms in mud (`idx.contact_geoms`: the
    bellies at `mud_depth`, then each foot's own from the mud state, `foot_support_depth`)."""
    belly = jnp.broadcast_to(tp.mud_depth, (len(idx.belly_geoms),))
    return jnp.concatenate([belly, foot_support_depth(tp, userdata)])


def apply_to_model(model, tp: TerrainParams, idx, data):
    """`model` with the terrain's position-dependent contact properties for this env's pose:
    friction and margin of the robot's contact geoms (they have priority over the floor, so
    their friction is the contact's; the margin adds to the floor's 0) from where each geom is
    and, for the feet, the mud's state under them (`data.userdata`, `mud_state`).

    Args:
      model: mjx.Model (unbatched; call inside vmap).
      tp: this env's terrain.
      idx: robot.Indices.
      data: mjx.Data: geom positions [ngeom, 3] (m) and the mud state.
    """
    g = idx.contact_geoms
    friction, margin = contact_properties(tp, data.geom_xpos[g, 1], contact_depths(tp, idx, data.userdata))
    return model.replace(
        geom_friction=model.geom_friction.at[g].set(friction),
        geom_margin=model.geom_margin.at[g].set(margin),
    )


def immersion(pos_z: jax.Array, radius: float) -> jax.Array:
    """Immersed fraction [n] of a sphere or horizontal capsule of `radius` centred at height pos_z
    [n] below the mud surface z = 0: 0 above it, 1 fully under, linear in the depth of its lowest
    point in between (softened over ~1 mm so that it is smooth)."""
    depth = (radius - pos_z) / (2.0 * radius)
    k = 2.0 * radius / 1e-3
    return (jax.nn.softplus(k * depth) - jax.nn.softplus(k * (depth - 1.0))) / k


def point_velocity(
    cvel: jax.Array, subtree_com: jax.Array, bodies: np.ndarray, root: int, points: jax.Array
) -> jax.Array:
    """World linear velocity [n, 3] of points [n, 3] fixed to `bodies` [n] (MuJoCo c-frame)."""
    ang, lin = cvel[bodies, :3], cvel[bodies, 3:]
    return lin + jnp.cross(ang, points - subtree_com[root])


def point_jacobians(cdof: jax.Array, subtree_com: jax.Array, chain: np.ndarray, root: int, points):
    """Translational Jacobians [n, 3, nv] of points [n, 3]; chain [n, nv] marks the dofs that
    move each point's body (its ancestors' dofs)."""
    offset = points - subtree_com[root]  # [n, 3]
    jp = cdof[None, :, 3:] + jnp.cross(cdof[None, :, :3], offset[:, None, :])  # [n, nv, 3]
    return jnp.swapaxes(jp * jnp.asarray(chain, cdof.dtype)[:, :, None], 1, 2)


def mud_forces(tp: TerrainParams, model, data, idx, sim_dt: float, link_radius: float, foot_radius: float):
    """Mud resistance on the robot as generalized forces `qfrc_applied` [nv] [N or N m].

    Per part: a damping tensor D_i = s(y) immersion (B_t t t^T + B_n (n n^T + z z^T)) on the body
    links' belly geoms (t along the link, n across it, z vertical) and s(y) immersion B_foot I on
    the feet, i.e. a force F_i = -D_i v_i at the part from outside. Over all parts together this is
    the joint damping C = sum_i J_i^T D_i J_i, and the backward-Euler (implicit) drag force on the
    unconstrained robot over one step h is

        qfrc = -C (M + h C)^-1 M qvel    (= sum_i J_i^T F_i with F = -(I + h D J M^-1 J^T)^-1 D J qvel),

    stable for any D (an explicit -D v blew up above ~60 N s/m on a foot). M + h C is symmetric
    positive definite and solved by Cholesky, like MJX's own mass matrix (the result does not
    depend on the batch size).
    Args:
      tp: this env's terrain.
      model: mjx.Model.
      data: mjx.Data (after a step: kinematics, cdof and the mass matrix of its positions).
      idx: robot.Indices.
      sim_dt: simulation step h [s].
    """
    belly, feet = idx.belly_geoms, idx.foot_geoms
    geoms = np.concatenate([belly, feet])
    pts = data.geom_xpos[geoms]
    J = point_jacobians(data.cdof, data.subtree_com, idx.point_chain, idx.root_body, pts)  # [n, 3, nv]
    # Damping tensors [n, 3, 3].
    axis = data.geom_xmat[belly][:, :, 2]  # capsule axis = the link's lateral direction (world)
    lateral = axis.at[:, 2].set(0.0)
    lateral = lateral / jnp.maximum(jnp.linalg.norm(lateral, axis=-1, keepdims=True), 1e-6)
    ez = jnp.array([0.0, 0.0, 1.0])
    along = jnp.cross(ez, lateral)  # the link's long axis in the horizontal plane
    outer = lambda a: a[:, :, None] * a[:, None, :]  # noqa: E731
    d_link = tp.mud_drag_tangential * outer(along) + tp.mud_drag_normal * (outer(lateral) + outer(ez[None]))
    d_foot = jnp.broadcast_to(tp.mud_drag_foot * jnp.eye(3), (len(feet), 3, 3))
    w = mud_weight(tp, pts[:, 1]) * jnp.concatenate(
        [immersion(pts[: len(belly), 2], link_radius), immersion(pts[len(belly) :, 2], foot_radius)]
    )
    D = w[:, None, None] * jnp.concatenate([d_link, d_foot])
    # Products written as multiply-and-sum, not dot: XLA's CPU dot kernels round differently with
    # the batch size, and a sweep's result must not depend on how it is chunked (tests/test_sweep.py).
    DJ = jnp.sum(D[:, :, :, None] * J[:, None, :, :], axis=2)  # [n, 3, nv]
    C = jnp.sum(J[:, :, :, None] * DJ[:, :, None, :], axis=(0, 1))  # [nv, nv] joint-space damping
    M = mjx.full_m(model, data)  # [nv, nv]
    # qvel is current (data.cvel is from the forward pass before the last integration, one step
    # old: a lagged velocity in a stiff damping loop is unstable).
    Mv = jnp.sum(M * data.qvel[None, :], axis=1)
    z = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M + sim_dt * C), Mv)
    return -jnp.sum(C * z[None, :], axis=1)


# ----- yielding mud under the feet ---------------------------------------------------------
MUD_STATE_SIZE = C.MUD_STATE_SIZE
"""Per-env mud state carried in `mjx.Data.userdata` [8] (zeros: undisturbed mud, so every reset
of the physics state resets it): each foot's breakdown 1 - structure [4], then how far its
support lies below the intact-structure depth [4] (m)."""


def foot_support_depth(tp: TerrainParams, userdata: jax.Array) -> jax.Array:
    """Depth below the surface [4] (m) at which each foot finds support, from the mud state."""
    breakdown, excess = userdata[:4], userdata[4:8]
    return _structure_depth(tp, breakdown) + excess


def _structure_depth(tp: TerrainParams, breakdown: jax.Array) -> jax.Array:
    """Support depth [m] of mud whose structure is 1 - breakdown: from intact to liquid as
    breakdown^p (p `mud_support_exponent`)."""
    shape = jnp.power(breakdown, tp.mud_support_exponent)
    return tp.mud_foot_depth_intact + (tp.mud_foot_depth_liquid - tp.mud_foot_depth_intact) * shape


def mud_state(tp: TerrainParams, data, idx, sim_dt: float, foot_radius: float) -> jax.Array:
    """The mud state [8] (`MUD_STATE_SIZE`) after one substep of h = sim_dt from `data.userdata`.

    Thixotropic, yield-stress mud: each foot's structure lambda in [0, 1] heals at rest and breaks
    down while the foot moves through the mud fast,

        d lambda / dt = [(1 - lambda) - w (|u| / u_c)^m lambda] / tau,

    with u the foot's velocity [m/s], w = s(y) x immersion, u_c `mud_critical_speed`, m
    `mud_breakdown_exponent`, tau `mud_heal_time`; integrated exactly over the substep with u frozen
    (unconditionally stable, lambda stays in [0, 1]). Intact mud (lambda = 1) carries a foot at
    `mud_foot_depth_intact`, liquefied mud (lambda = 0) at `mud_foot_depth_liquid`, as (1 -
    lambda)^p in between (`mud_support_exponent`). The support is a contact surface
    (`contact_properties`), so MuJoCo's solver carries a static load on it exactly and resists
    sliding with Coulomb friction, as a yield stress does;
    a foot kept fast keeps the mud liquid and sinks through it. Breaking down lowers the support at
    once (the foot sinks onto it); healing raises it only up to the foot's lowest point (mud that
    sets around a sunk foot holds it where it is; it never lifts it). With the intact and liquid
    depths equal the mud never yields and the support is `mud_foot_depth_intact` exactly (course v2).

    Args:
      tp: this env's terrain.
      data: mjx.Data (after a step: kinematics and cdof of its positions; qvel current).
      idx: robot.Indices.
      sim_dt: simulation step h [s].
      foot_radius: foot sphere radius a [m].
    """
    feet = idx.foot_geoms
    pts = data.geom_xpos[feet]  # [4, 3]
    chain = idx.point_chain[len(idx.belly_geoms) :]
    J = point_jacobians(data.cdof, data.subtree_com, chain, idx.root_body, pts)  # [4, 3, nv]
    u = jnp.sum(J * data.qvel[None, None, :], axis=-1)  # [4, 3] foot velocity through the mud
    speed = jnp.sqrt(jnp.sum(u * u, axis=-1) + 1e-8)
    blend = mud_weight(tp, pts[:, 1])
    w = blend * immersion(pts[:, 2], foot_radius)
    breakdown, excess = data.userdata[:4], data.userdata[4:8]
    lam = 1.0 - breakdown
    log_rate = jnp.clip(tp.mud_breakdown_exponent * jnp.log(speed / tp.mud_critical_speed), -60.0, 30.0)
    rate = w * jnp.exp(log_rate)
    lam_eq = 1.0 / (1.0 + rate)
    lam_new = lam_eq + (lam - lam_eq) * jnp.exp(-(1.0 + rate) * sim_dt / tp.mud_heal_time)
    breakdown_new = 1.0 - lam_new
    old = _structure_depth(tp, breakdown) + excess
    new = _structure_depth(tp, breakdown_new)
    foot_bottom = foot_radius - pts[:, 2]  # depth of the foot's lowest point below the surface [m]
    # The surface that carries the foot lies at support x s(y) (`contact_properties`): healing may
    # raise it to the foot's lowest point, not above it (in the ground-to-mud transition too).
    highest = foot_bottom / jnp.maximum(blend, 1e-6)
    support = jnp.where(new >= old, new, jnp.maximum(new, jnp.minimum(old, highest)))
    return jnp.concatenate([breakdown_new, support - new])
