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

# The substep's terrain physics (mud_weight, contact_properties, contact_depths, immersion,
# point_velocity, point_jacobians, mud_forces, mud_state) is written once against an array namespace
# `xp`: jax.numpy (default; the MJX path, traced per env and vmapped) or numpy (sim.backend=c's host
# loop, `cphysics`, float64 over a batch). Leading batch axes are allowed throughout: a TerrainParams
# field is a scalar per env ([] under vmap, [num_envs] on the host) and is broadcast with `_per_env`.


def _per_env(x, trailing: int, xp=jnp):
    """A per-env terrain parameter (shape [] or [num_envs]) reshaped to broadcast against an array with
    `trailing` more axes per env."""
    x = xp.asarray(x)
    return xp.reshape(x, x.shape + (1,) * trailing)


FIELDS = tuple(TerrainConfig.__dataclass_fields__)
BUILD_TIME_FIELDS = ("contact_stiffness", "contact_damping")
"""Terrain fields read when the model is built (the contacts' solref): set them in the config;
per-env values of them (a sweep, `batched`) are refused, since they would change nothing."""
PER_ENV_FIELDS = tuple(f for f in FIELDS if f not in BUILD_TIME_FIELDS)
DEPTH_FIELDS = ("mud_depth", "mud_foot_depth_intact", "mud_foot_depth_liquid")
"""The support depths in mud (bellies, feet in intact and in liquefied mud): one value for all three
is course v2's unyielding mud of that depth."""


def _cross(a, b, xp=jnp):
    """Cross product over the last axis (jnp.cross under JAX; written out under numpy, whose
    np.cross is slow on small trailing axes)."""
    if xp is jnp:
        return jnp.cross(a, b)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack(np.broadcast_arrays(a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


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


def edge_ramp(x: jax.Array, xp=jnp) -> jax.Array:
    """Quintic smootherstep of x [-]: 0 for x <= 0, 1 for x >= 1, 6x^5 - 15x^4 + 10x^3 between
    (C2: value, slope and curvature continuous; exactly 0 and 1 outside the ramp)."""
    x = xp.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def mud_weight(tp: TerrainParams, y: jax.Array, xp=jnp) -> jax.Array:
    """How much of the mud's properties apply at course position y [m]: 0 ground, 1 mud.

    A product of two quintic ramps (`edge_ramp`), each RAMP_WIDTHS x `transition_width` wide and
    centred on `mud_start` and `mud_end` (0.5 there), with compact support: exactly 0 farther than
    3.75 w outside the mud and exactly 1 farther than that inside it, so a property of mud the robot
    has not reached cannot change its motion by a single bit (a logistic blend never reaches 0:
    its 1e-9 of mud margin and drag on firm ground moved PAPER_GROUND's progress)."""
    n = xp.ndim(y) - xp.ndim(tp.mud_start)  # y's axes past the env's (y [..., n_points] or [])
    start, end = _per_env(tp.mud_start, n, xp), _per_env(tp.mud_end, n, xp)
    span = RAMP_WIDTHS * _per_env(tp.transition_width, n, xp)
    return edge_ramp((y - start) / span + 0.5, xp) * edge_ramp((end - y) / span + 0.5, xp)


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


def contact_properties(tp: TerrainParams, y: jax.Array, depth: jax.Array | None = None, xp=jnp):
    """Friction [n, 3] and contact margin [n] (m, <= 0) of contact geoms at positions y [n] (m).

    The margin -depth s(y) lowers the surface that carries a geom to where the mud supports it:
    `depth` [n] (m) per geom, default `mud_depth` (a belly's; the robot's feet have their own,
    `contact_depths`)."""
    s = mud_weight(tp, y, xp)
    ground, mud = _per_env(tp.ground_friction, 1, xp), _per_env(tp.mud_friction, 1, xp)
    mu = (1.0 - s) * ground + s * mud
    friction = xp.stack([mu, xp.full_like(mu, 0.005), xp.full_like(mu, 1e-4)], axis=-1)
    return friction, -(_per_env(tp.mud_depth, 1, xp) if depth is None else depth) * s


def contact_depths(tp: TerrainParams, idx, userdata: jax.Array, xp=jnp) -> jax.Array:
    """Support depth [n_contact] (m) of the robot's contact geoms in mud (`idx.contact_geoms`: the
    bellies at `mud_depth`, then each foot's own from the mud state, `foot_support_depth`)."""
    feet = foot_support_depth(tp, userdata, xp)
    belly = xp.broadcast_to(_per_env(tp.mud_depth, 1, xp), feet.shape[:-1] + (len(idx.belly_geoms),))
    return xp.concatenate([belly, feet], axis=-1)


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


def immersion(pos_z: jax.Array, radius: float, xp=jnp) -> jax.Array:
    """Immersed fraction [n] of a sphere or horizontal capsule of `radius` centred at height pos_z
    [n] below the mud surface z = 0: 0 above it, 1 fully under, linear in the depth of its lowest
    point in between (softened over ~1 mm so that it is smooth)."""
    depth = (radius - pos_z) / (2.0 * radius)
    k = 2.0 * radius / 1e-3
    softplus = lambda x: xp.logaddexp(x, 0.0)  # noqa: E731  (jax.nn.softplus's own definition)
    return (softplus(k * depth) - softplus(k * (depth - 1.0))) / k


def point_velocity(
    cvel: jax.Array, subtree_com: jax.Array, bodies: np.ndarray, root: int, points: jax.Array, xp=jnp
) -> jax.Array:
    """World linear velocity [..., n, 3] of points [..., n, 3] fixed to `bodies` [n] (MuJoCo c-frame)."""
    ang, lin = cvel[..., bodies, :3], cvel[..., bodies, 3:]
    return lin + _cross(ang, points - subtree_com[..., root, None, :], xp)


def point_jacobians(cdof: jax.Array, subtree_com: jax.Array, chain: np.ndarray, root: int, points, xp=jnp):
    """Translational Jacobians [..., n, 3, nv] of points [..., n, 3]; chain [n, nv] marks the dofs
    that move each point's body (its ancestors' dofs)."""
    offset = points - subtree_com[..., root, None, :]  # [..., n, 3]
    if xp is np:  # row by row in the [..., n, 3, nv] layout (numpy's cross and swap copy a lot)
        ang, lin = np.moveaxis(cdof[..., None, :, :3], -1, 0), np.moveaxis(cdof[..., None, :, 3:], -1, 0)
        o = np.moveaxis(offset[..., :, None, :], -1, 0)  # [3][..., n, 1]
        nxt = lambda i, j: (i + j) % 3  # noqa: E731
        rows = [lin[i] + ang[nxt(i, 1)] * o[nxt(i, 2)] - ang[nxt(i, 2)] * o[nxt(i, 1)] for i in range(3)]
        return np.stack(rows, axis=-2) * chain[:, None, :]
    jp = cdof[..., None, :, 3:] + _cross(cdof[..., None, :, :3], offset[..., :, None, :], xp)  # [.,n,nv,3]
    return xp.swapaxes(jp * xp.asarray(chain, cdof.dtype)[:, :, None], -1, -2)


def mud_forces(
    tp: TerrainParams, model, data, idx, sim_dt: float, link_radius: float, foot_radius: float, M=None, xp=jnp
):
    """Mud resistance on the robot as generalized forces `qfrc_applied` [..., nv] [N or N m].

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
      model: mjx.Model (read for the mass matrix when M is None).
      data: mjx.Data, or any object with its fields (after a step: kinematics and cdof of its
        positions; geom_xmat [..., ngeom, 3, 3]).
      idx: robot.Indices.
      sim_dt: simulation step h [s].
      M: the dense mass matrix [..., nv, nv] (default: `mjx.full_m(model, data)`).
      xp: array namespace (jax.numpy; numpy for the C backend's host loop).
    """
    belly, feet = idx.belly_geoms, idx.foot_geoms
    geoms = np.concatenate([belly, feet])
    pts = data.geom_xpos[..., geoms, :]
    nb = len(belly)
    depth = [immersion(pts[..., :nb, 2], link_radius, xp), immersion(pts[..., nb:, 2], foot_radius, xp)]
    w = mud_weight(tp, pts[..., 1], xp) * xp.concatenate(depth, axis=-1)
    if xp is np:
        return _host_mud_forces(tp, data, M, idx, sim_dt, w)
    D = _damping_tensors(tp, data.geom_xmat[..., belly, :, :], w, len(feet), xp)
    J = point_jacobians(data.cdof, data.subtree_com, idx.point_chain, idx.root_body, pts, xp)  # [n, 3, nv]
    # Products written as multiply-and-sum, not dot: XLA's CPU dot kernels round differently with
    # the batch size, and a sweep's result must not depend on how it is chunked (tests/test_sweep.py).
    DJ = xp.sum(D[..., :, :, :, None] * J[..., :, None, :, :], axis=-2)  # [..., n, 3, nv]
    C = xp.sum(J[..., :, :, :, None] * DJ[..., :, :, None, :], axis=(-4, -3))  # [..., nv, nv] damping
    if M is None:
        M = mjx.full_m(model, data)  # [nv, nv]
    # qvel is current (data.cvel is from the forward pass before the last integration, one step
    # old: a lagged velocity in a stiff damping loop is unstable).
    Mv = xp.sum(M * data.qvel[..., None, :], axis=-1)
    z = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M + sim_dt * C), Mv)
    return -xp.sum(C * z[..., None, :], axis=-1)


def _damping_tensors(tp: TerrainParams, belly_xmat, w, n_feet: int, xp=jnp):
    """The parts' damping tensors D [..., n, 3, 3] (`mud_forces`) from the belly geoms' frames
    [..., n_belly, 3, 3] and the parts' mud weights w [..., n] (s(y) x immersion)."""
    axis = belly_xmat[..., 2]  # capsule axis = the link's lateral direction (world)
    lateral = xp.where(np.array([True, True, False]), axis, 0.0)
    lateral = lateral / xp.maximum(xp.linalg.norm(lateral, axis=-1, keepdims=True), 1e-6)
    ez = xp.asarray(np.array([0.0, 0.0, 1.0], np.float32), lateral.dtype)
    along = _cross(ez, lateral, xp)  # the link's long axis in the horizontal plane
    outer = lambda a: a[..., :, None] * a[..., None, :]  # noqa: E731
    tangential, normal = _per_env(tp.mud_drag_tangential, 3, xp), _per_env(tp.mud_drag_normal, 3, xp)
    d_link = tangential * outer(along) + normal * (outer(lateral) + outer(ez))
    eye = xp.asarray(np.eye(3, dtype=np.float32), lateral.dtype)
    d_foot = xp.broadcast_to(_per_env(tp.mud_drag_foot, 3, xp) * eye, d_link.shape[:-3] + (n_feet, 3, 3))
    return w[..., None, None] * xp.concatenate([d_link, d_foot], axis=-3)


def _host_mud_forces(tp: TerrainParams, data, M, idx, sim_dt: float, w):
    """`mud_forces` in numpy (the C backend's host loop; data fields [num_envs, ...], w [num_envs,
    n]): the same law, -C (M + h C)^-1 M qvel with C = sum_i J_i^T D_i J_i, with the products as
    batched matmuls (numpy rounds each env the same at any batch size) and only for the envs with
    a part in the mud; elsewhere D = 0, so C = 0 and the force is exactly 0 (the JAX path's -0 x z)."""
    qvel = data.qvel
    out = np.zeros_like(qvel)
    on = np.flatnonzero(np.any(w > 0.0, axis=-1))
    if on.size == 0:
        return out
    belly, geoms = idx.belly_geoms, np.concatenate([idx.belly_geoms, idx.foot_geoms])
    tp_on = jax.tree.map(lambda x: np.asarray(x)[on], tp)
    D = _damping_tensors(tp_on, data.geom_xmat[on][:, belly], w[on], len(idx.foot_geoms), np)
    J = point_jacobians(data.cdof[on], data.subtree_com[on], idx.point_chain, idx.root_body,
                        data.geom_xpos[on][:, geoms], np)  # [k, n, 3, nv]
    k, nv = len(on), qvel.shape[-1]
    DJ = (D @ J).reshape(k, -1, nv)  # [k, 3n, nv]
    C = np.swapaxes(J.reshape(k, -1, nv), 1, 2) @ DJ  # [k, nv, nv]
    Mk, v = M[on], qvel[on][..., None]
    z = np.linalg.solve(Mk + sim_dt * C, Mk @ v)
    out[on] = -(C @ z)[..., 0]
    return out


# ----- yielding mud under the feet ---------------------------------------------------------
MUD_STATE_SIZE = C.MUD_STATE_SIZE
"""Per-env mud state carried in `mjx.Data.userdata` [8] (zeros: undisturbed mud, so every reset
of the physics state resets it): each foot's breakdown 1 - structure [4], then how far its
support lies below the intact-structure depth [4] (m)."""


def foot_support_depth(tp: TerrainParams, userdata: jax.Array, xp=jnp) -> jax.Array:
    """Depth below the surface [..., 4] (m) at which each foot finds support, from the mud state."""
    breakdown, excess = userdata[..., :4], userdata[..., 4:8]
    return _structure_depth(tp, breakdown, xp) + excess


def _structure_depth(tp: TerrainParams, breakdown: jax.Array, xp=jnp) -> jax.Array:
    """Support depth [..., 4] (m) of mud whose structure is 1 - breakdown [..., 4]: from intact to
    liquid as breakdown^p (p `mud_support_exponent`)."""
    shape = xp.power(breakdown, _per_env(tp.mud_support_exponent, 1, xp))
    intact, liquid = _per_env(tp.mud_foot_depth_intact, 1, xp), _per_env(tp.mud_foot_depth_liquid, 1, xp)
    return intact + (liquid - intact) * shape


def mud_state(tp: TerrainParams, data, idx, sim_dt: float, foot_radius: float, xp=jnp) -> jax.Array:
    """The mud state [..., 8] (`MUD_STATE_SIZE`) after one substep of h = sim_dt from `data.userdata`.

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
      data: mjx.Data, or any object with its fields (after a step: kinematics and cdof of its
        positions; qvel current).
      idx: robot.Indices.
      sim_dt: simulation step h [s].
      foot_radius: foot sphere radius a [m].
      xp: array namespace (jax.numpy; numpy for the C backend's host loop).
    """
    feet = idx.foot_geoms
    pts = data.geom_xpos[..., feet, :]  # [..., 4, 3]
    chain = idx.point_chain[len(idx.belly_geoms) :]
    if xp is np:  # J qvel without J: chain-masked sums of cdof qvel (the same velocity, fewer flops)
        motion = data.cdof * data.qvel[..., :, None]  # [..., nv, 6]
        ang, lin = chain @ motion[..., :3], chain @ motion[..., 3:]  # [..., 4, 3]
        u = lin + _cross(ang, pts - data.subtree_com[..., idx.root_body, None, :], np)
    else:
        J = point_jacobians(data.cdof, data.subtree_com, chain, idx.root_body, pts, xp)  # [..., 4, 3, nv]
        u = xp.sum(J * data.qvel[..., None, None, :], axis=-1)  # [..., 4, 3] foot velocity through the mud
    speed = xp.sqrt(xp.sum(u * u, axis=-1) + 1e-8)
    blend = mud_weight(tp, pts[..., 1], xp)
    w = blend * immersion(pts[..., 2], foot_radius, xp)
    breakdown, excess = data.userdata[..., :4], data.userdata[..., 4:8]
    lam = 1.0 - breakdown
    exponent, critical = _per_env(tp.mud_breakdown_exponent, 1, xp), _per_env(tp.mud_critical_speed, 1, xp)
    log_rate = xp.clip(exponent * xp.log(speed / critical), -60.0, 30.0)
    rate = w * xp.exp(log_rate)
    lam_eq = 1.0 / (1.0 + rate)
    lam_new = lam_eq + (lam - lam_eq) * xp.exp(-(1.0 + rate) * sim_dt / _per_env(tp.mud_heal_time, 1, xp))
    breakdown_new = 1.0 - lam_new
    old = _structure_depth(tp, breakdown, xp) + excess
    new = _structure_depth(tp, breakdown_new, xp)
    foot_bottom = foot_radius - pts[..., 2]  # depth of the foot's lowest point below the surface [m]
    # The surface that carries the foot lies at support x s(y) (`contact_properties`): healing may
    # raise it to the foot's lowest point, not above it (in the ground-to-mud transition too).
    highest = foot_bottom / xp.maximum(blend, 1e-6)
    support = xp.where(new >= old, new, xp.maximum(new, xp.minimum(old, highest)))
    return xp.concatenate([breakdown_new, support - new], axis=-1)
