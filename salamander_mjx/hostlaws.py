"""The env's substep laws compiled for the host (Numba): the C backend's twin of the JAX laws.

`sim.backend=c` runs the whole substep loop of a control step on the host (`cphysics`): per substep
the servo law and torque-speed envelope (`env.servo_targets_from`, `servo.limit_speed`), the mud's
state under the feet (`terrain.mud_state`), the mud forces (`terrain.mud_forces`), the contact
properties (`terrain.contact_properties`, `contact_depths`), then C MuJoCo's batched `mj_step`, then
the peak speeds the bad-state guard reads (`env._peak`); before the loop, the CPG's setpoints for all
substeps (`cpg.step`, `cpg.body_setpoints`, `cpg.limb_phase`: it does not depend on the physics).
This module is those equations written per
env in float64 and compiled with Numba (`prange` over the envs), so that one substep's laws cost
about as much as a few C function calls instead of a pass of XLA or numpy over [num_envs, ...]
arrays (docs/performance.md). The JAX functions named above stay the reference: the MJX backend
runs them, and tests/test_c_backend.py checks this twin against them, law by law.

Per env, the arrays are MjData's own layout (float64): qpos [nq], qvel [nv], geom_xpos [ngeom, 3],
geom_xmat [ngeom, 9], subtree_com [nbody, 3], cdof [nv, 6], cvel [nbody, 6], xipos [nbody, 3], the
sparse mass matrix M [nM] (`dense[i, j] = M[m_index[i, j]]`, index nM meaning 0). Terrain parameters
come as `tp` [num_envs, len(terrain.FIELDS)] in `terrain.FIELDS` order.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from salamander_mjx import constants as C
from salamander_mjx import cpg, terrain

_F = {f: i for i, f in enumerate(terrain.FIELDS)}
_MUD_START, _MUD_END, _WIDTH = _F["mud_start"], _F["mud_end"], _F["transition_width"]
_GROUND_MU, _MUD_MU, _MUD_DEPTH = _F["ground_friction"], _F["mud_friction"], _F["mud_depth"]
_D_INTACT, _D_LIQUID = _F["mud_foot_depth_intact"], _F["mud_foot_depth_liquid"]
_EXPONENT = _F["mud_support_exponent"]
_U_CRIT, _M_BREAK, _TAU = _F["mud_critical_speed"], _F["mud_breakdown_exponent"], _F["mud_heal_time"]
_B_FOOT, _B_NORMAL, _B_TANGENT = _F["mud_drag_foot"], _F["mud_drag_normal"], _F["mud_drag_tangential"]
_RAMP = terrain.RAMP_WIDTHS
_TWO_PI = 2.0 * math.pi
_INCOMING = np.asarray(cpg.INCOMING, np.int64)  # [20, MAX_INCOMING] the sender of each incoming edge
_BODY_JOINT_PAIR = np.asarray(cpg.BODY_JOINT_PAIR, np.int64)
_N_OSC, _N_IN, _N_BODY = cpg.N_OSC, cpg.MAX_INCOMING, cpg.N_BODY_OSC // 2


class Robot(NamedTuple):
    """The static tables the laws read (numpy; from `robot.Indices` and the model's actuators)."""

    belly_geoms: np.ndarray  # [n_link] int
    foot_geoms: np.ndarray  # [4] int
    point_chain: np.ndarray  # [n_link + 4, nv] float64, 1 where a dof moves the point's body
    root_body: int
    girdle_bodies: np.ndarray  # [2] int
    limb_qpos: np.ndarray  # [4] int
    joint_qpos: np.ndarray  # [10] int (ctrl order)
    joint_dof: np.ndarray  # [10] int
    kp: np.ndarray  # [10] float64
    kv: np.ndarray  # [10]
    torque: np.ndarray  # [10] N m
    rated_speed: float  # rad/s
    no_load_speed: float  # rad/s; 0: no envelope
    limb_ahead: float  # rad (`env.LIMB_AHEAD`)
    sim_dt: float  # s
    link_radius: float  # m
    foot_radius: float  # m


# ----- scalar pieces (the same formulas as terrain.py / servo.py / env.py) ---------------------------
@numba.njit(cache=True, inline="always")
def _edge_ramp(x):
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


@numba.njit(cache=True, inline="always")
def _mud_weight(tp, y):
    span = _RAMP * tp[_WIDTH]
    return _edge_ramp((y - tp[_MUD_START]) / span + 0.5) * _edge_ramp((tp[_MUD_END] - y) / span + 0.5)


@numba.njit(cache=True, inline="always")
def _softplus(x):
    return max(x, 0.0) + math.log1p(math.exp(-abs(x)))


@numba.njit(cache=True, inline="always")
def _immersion(z, radius):
    depth = (radius - z) / (2.0 * radius)
    k = 2.0 * radius / 1e-3
    return (_softplus(k * depth) - _softplus(k * (depth - 1.0))) / k


@numba.njit(cache=True, inline="always")
def _structure_depth(tp, breakdown):
    shape = breakdown ** tp[_EXPONENT]
    return tp[_D_INTACT] + (tp[_D_LIQUID] - tp[_D_INTACT]) * shape


@numba.njit(cache=True, inline="always")
def _jacobian(cdof, subtree_com, chain_row, root, p, out):
    """Translational Jacobian [3, nv] of world point p fixed to the body whose dofs chain_row marks."""
    ox, oy, oz = p[0] - subtree_com[root, 0], p[1] - subtree_com[root, 1], p[2] - subtree_com[root, 2]
    for j in range(cdof.shape[0]):
        c = chain_row[j]
        wx, wy, wz = cdof[j, 0], cdof[j, 1], cdof[j, 2]
        out[0, j] = c * (cdof[j, 3] + (wy * oz - wz * oy))
        out[1, j] = c * (cdof[j, 4] + (wz * ox - wx * oz))
        out[2, j] = c * (cdof[j, 5] + (wx * oy - wy * ox))


# ----- one env ---------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _servo(qpos, qvel, body, limb, rb_limb_qpos, rb_joint_qpos, rb_joint_dof, kp, kv, torque,
           rated, no_load, ahead, ctrl):
    nb = body.shape[0]
    for k in range(nb):
        ctrl[k] = body[k]
    for k in range(limb.shape[0]):
        q = qpos[rb_limb_qpos[k]]
        x = limb[k] - q + ahead
        lag = x - _TWO_PI * math.floor(x / _TWO_PI) - ahead
        ctrl[nb + k] = q + max(lag, 0.0)
    if no_load <= 0.0:
        return
    for k in range(ctrl.shape[0]):
        q, qd = qpos[rb_joint_qpos[k]], qvel[rb_joint_dof[k]]
        tau = kp[k] * (ctrl[k] - q) - kv[k] * qd
        cap = torque[k] * min(max((no_load - abs(qd)) / (no_load - rated), 0.0), 1.0)
        hi = cap if qd > 0.0 else torque[k]
        lo = -cap if qd < 0.0 else -torque[k]
        if min(tau, torque[k]) > hi or max(tau, -torque[k]) < lo:
            ctrl[k] = q + (min(max(tau, lo), hi) + kv[k] * qd) / kp[k]


@numba.njit(cache=True)
def _mud_state(tp, qvel, geom_xpos, cdof, subtree_com, mud, feet, chain, n_link, root, h, radius, jac, out):
    n_feet = feet.shape[0]
    for f in range(n_feet):
        p = geom_xpos[feet[f]]
        _jacobian(cdof, subtree_com, chain[n_link + f], root, p, jac)
        s2 = 1e-8
        for a in range(3):
            u = 0.0
            for j in range(qvel.shape[0]):
                u += jac[a, j] * qvel[j]
            s2 += u * u
        speed = math.sqrt(s2)
        blend = _mud_weight(tp, p[1])
        w = blend * _immersion(p[2], radius)
        breakdown, excess = mud[f], mud[n_feet + f]
        lam = 1.0 - breakdown
        log_rate = min(max(tp[_M_BREAK] * math.log(speed / tp[_U_CRIT]), -60.0), 30.0)
        rate = w * math.exp(log_rate)
        lam_eq = 1.0 / (1.0 + rate)
        lam_new = lam_eq + (lam - lam_eq) * math.exp(-(1.0 + rate) * h / tp[_TAU])
        breakdown_new = 1.0 - lam_new
        old = _structure_depth(tp, breakdown) + excess
        new = _structure_depth(tp, breakdown_new)
        highest = (radius - p[2]) / max(blend, 1e-6)
        support = new if new >= old else max(new, min(old, highest))
        out[f] = breakdown_new
        out[n_feet + f] = support - new


@numba.njit(cache=True)
def _mud_forces(tp, qvel, geom_xpos, geom_xmat, cdof, subtree_com, m_sparse, m_index, belly, feet, chain,
                root, h, link_radius, foot_radius, jac, dj, cmat, amat, d, mv, out):
    """`terrain.mud_forces` of one env into out [nv]; jac, dj [3, nv], cmat, amat [nv, nv], d [3, 3],
    mv [nv]: work arrays. The Jacobian of a point is zero in the dofs that do not move its body
    (chain 0): those rows and columns of J^T D J are skipped."""
    nv = qvel.shape[0]
    n_link = belly.shape[0]
    for a in range(nv):
        out[a] = 0.0
        for b in range(nv):
            cmat[a, b] = 0.0
    any_mud = False
    for i in range(n_link + feet.shape[0]):
        g = belly[i] if i < n_link else feet[i - n_link]
        p = geom_xpos[g]
        w = _mud_weight(tp, p[1])
        if w == 0.0:
            continue
        w *= _immersion(p[2], link_radius if i < n_link else foot_radius)
        if w == 0.0:
            continue
        any_mud = True
        if i < n_link:  # the link's capsule axis (its lateral direction) is xmat's third column
            lx, ly = geom_xmat[g, 2], geom_xmat[g, 5]
            norm = max(math.sqrt(lx * lx + ly * ly), 1e-6)
            lat = (lx / norm, ly / norm, 0.0)
            along = (-lat[1], lat[0], 0.0)
            for r in range(3):
                for c in range(3):
                    ez = 1.0 if (r == 2 and c == 2) else 0.0
                    normal = tp[_B_NORMAL] * (lat[r] * lat[c] + ez)
                    d[r, c] = w * (tp[_B_TANGENT] * along[r] * along[c] + normal)
        else:
            for r in range(3):
                for c in range(3):
                    d[r, c] = w * tp[_B_FOOT] if r == c else 0.0
        _jacobian(cdof, subtree_com, chain[i], root, p, jac)
        for r in range(3):
            for j in range(nv):
                dj[r, j] = d[r, 0] * jac[0, j] + d[r, 1] * jac[1, j] + d[r, 2] * jac[2, j]
        for a in range(nv):
            if chain[i, a] == 0.0:
                continue
            for b in range(nv):
                if chain[i, b] == 0.0:
                    continue
                cmat[a, b] += jac[0, a] * dj[0, b] + jac[1, a] * dj[1, b] + jac[2, a] * dj[2, b]
    if not any_mud:
        return
    # qfrc = -C (M + h C)^-1 M qvel, by Cholesky of M + h C (symmetric positive definite).
    nm = m_sparse.shape[0]
    for a in range(nv):
        mv[a] = 0.0
    for a in range(nv):
        for b in range(nv):
            k = m_index[a, b]
            m = m_sparse[k] if k < nm else 0.0
            amat[a, b] = m + h * cmat[a, b]
            mv[a] += m * qvel[b]
    for j in range(nv):  # in place: the lower triangle of amat becomes L
        s = amat[j, j]
        for k in range(j):
            s -= amat[j, k] * amat[j, k]
        amat[j, j] = math.sqrt(s)
        for i in range(j + 1, nv):
            s = amat[i, j]
            for k in range(j):
                s -= amat[i, k] * amat[j, k]
            amat[i, j] = s / amat[j, j]
    z = mv
    for i in range(nv):  # L y = Mv
        s = z[i]
        for k in range(i):
            s -= amat[i, k] * z[k]
        z[i] = s / amat[i, i]
    for i in range(nv - 1, -1, -1):  # L^T z = y
        s = z[i]
        for k in range(i + 1, nv):
            s -= amat[k, i] * z[k]
        z[i] = s / amat[i, i]
    for a in range(nv):
        s = 0.0
        for b in range(nv):
            s += cmat[a, b] * z[b]
        out[a] = -s


@numba.njit(cache=True)
def _contact(tp, geom_xpos, mud, belly, feet, friction, margin):
    n_link, n_feet = belly.shape[0], feet.shape[0]
    for i in range(n_link + n_feet):
        g = belly[i] if i < n_link else feet[i - n_link]
        s = _mud_weight(tp, geom_xpos[g, 1])
        friction[i, 0] = (1.0 - s) * tp[_GROUND_MU] + s * tp[_MUD_MU]
        friction[i, 1] = 0.005
        friction[i, 2] = 1e-4
        if i < n_link:
            depth = tp[_MUD_DEPTH]
        else:
            f = i - n_link
            depth = _structure_depth(tp, mud[f]) + mud[n_feet + f]
        margin[i] = -depth * s


# ----- the CPG (cpg.py) ----------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _sincos_small(x):
    """(sin x, cos x): Taylor polynomials to x^13 / x^14 for |x| <= 1 (error < 1e-12), where a phase
    increment of one (RK4 stage of a) 5 ms step lies (|x| <= 0.7 over the parameter ranges); libm
    beyond."""
    if abs(x) > 1.0:
        return math.sin(x), math.cos(x)
    x2 = x * x
    sin = x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (
        1.0 - x2 / 110.0 * (1.0 - x2 / 156.0))))))
    cos = 1.0 - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0 * (1.0 - x2 / 90.0 * (
        1.0 - x2 / 132.0 * (1.0 - x2 / 182.0))))))
    return sin, cos


@numba.njit(cache=True, inline="always")
def _rotate(s, c, delta, s_out, c_out):
    """sin and cos [20] of theta + delta from those of theta (angle sums: no libm call per step)."""
    for i in range(_N_OSC):
        sd, cd = _sincos_small(delta[i])
        si, ci = s[i], c[i]
        s_out[i] = si * cd + ci * sd
        c_out[i] = ci * cd - si * sd


@numba.njit(cache=True, inline="always")
def _cpg_derivative(nu, R, rho, w, cos_phi, sin_phi, s, c, r, rd, d_th, d_r, d_rd):
    """`cpg.derivative` of one env into d_th, d_r, d_rd [20], from the sines s and cosines c of the
    phases [20]: sin(theta_j - theta_i + phi) by the angle-sum identities."""
    for i in range(_N_OSC):
        acc = 0.0
        for m in range(_N_IN):
            j = _INCOMING[i, m]
            sin_d = s[j] * c[i] - c[j] * s[i]  # sin(theta_j - theta_i)
            cos_d = c[j] * c[i] + s[j] * s[i]
            acc += w[i, m] * r[j] * (sin_d * cos_phi[i, m] + cos_d * sin_phi[i, m])
        d_th[i] = _TWO_PI * nu[i] + acc
        d_r[i] = rd[i]
        d_rd[i] = rho * (0.25 * rho * (R[i] - r[i]) - rd[i])


@numba.njit(cache=True, parallel=True)
def cpg_substeps(nu, R, rho, eps, w_in, phi_in, phase, amplitude, rate, dt, rk4, gain, body, limb):
    """`SalamanderEnv._cpg_substeps` for every env: body.shape[0] CPG steps of dt [s] (RK4, or forward
    Euler when not rk4) from the state (phase, amplitude, rate [n, 20], updated in place), writing each
    step's body setpoints into body [n_substeps, n, 6] and limb phases (g theta mod 2 pi) into limb
    [n_substeps, n, 4]. nu, R [n, 20], rho [n], eps [n, 6], w_in, phi_in [n, 20, MAX_INCOMING]: the
    fields of `cpg.Unpacked`.

    The ODE reads the phases only through their sines and cosines: those are taken from libm once
    per call and carried through every stage and step by rotation (`_rotate`); the phases
    themselves are advanced as in `cpg.step` for the limb setpoints and the returned state."""
    n, n_sub = nu.shape[0], body.shape[0]
    for e in numba.prange(n):
        th, r, rd = phase[e], amplitude[e], rate[e]
        cos_phi, sin_phi = np.cos(phi_in[e]), np.sin(phi_in[e])
        s, c = np.sin(th), np.cos(th)
        k = np.empty((4, 3, _N_OSC))
        mid = np.empty((3, _N_OSC))
        s_mid, c_mid = np.empty(_N_OSC), np.empty(_N_OSC)
        for t in range(n_sub):
            _cpg_derivative(nu[e], R[e], rho[e], w_in[e], cos_phi, sin_phi, s, c, r, rd,
                            k[0, 0], k[0, 1], k[0, 2])
            if rk4:
                for stage in range(1, 4):
                    h = dt if stage == 3 else 0.5 * dt
                    for i in range(_N_OSC):
                        mid[0, i] = h * k[stage - 1, 0, i]
                        mid[1, i] = r[i] + h * k[stage - 1, 1, i]
                        mid[2, i] = rd[i] + h * k[stage - 1, 2, i]
                    _rotate(s, c, mid[0], s_mid, c_mid)
                    _cpg_derivative(nu[e], R[e], rho[e], w_in[e], cos_phi, sin_phi, s_mid, c_mid,
                                    mid[1], mid[2], k[stage, 0], k[stage, 1], k[stage, 2])
                for i in range(_N_OSC):
                    for q in range(3):
                        mid[q, i] = dt / 6.0 * (k[0, q, i] + 2.0 * k[1, q, i] + 2.0 * k[2, q, i] + k[3, q, i])
            else:
                for i in range(_N_OSC):
                    for q in range(3):
                        mid[q, i] = dt * k[0, q, i]
            _rotate(s, c, mid[0], s, c)
            for i in range(_N_OSC):
                th[i] = (th[i] + mid[0, i]) % _TWO_PI
                r[i] += mid[1, i]
                rd[i] += mid[2, i]
            for j in range(_BODY_JOINT_PAIR.shape[0]):
                a, b = _BODY_JOINT_PAIR[j], _BODY_JOINT_PAIR[j] + _N_BODY
                body[t, e, j] = eps[e, j] * (r[a] * (1.0 + c[a]) - r[b] * (1.0 + c[b]))
            for j in range(limb.shape[2]):
                limb[t, e, j] = (gain * th[_N_OSC - limb.shape[2] + j]) % _TWO_PI


# ----- a batch -----------------------------------------------------------------------------------------
@numba.njit(cache=True, parallel=True)
def before_step(tp, qpos, qvel, geom_xpos, geom_xmat, cdof, subtree_com, m_sparse, m_index, mud, body, limb,
                belly, feet, chain, root, limb_qpos, joint_qpos, joint_dof, kp, kv, torque, rated, no_load,
                ahead, h, link_radius, foot_radius, ctrl, qfrc, mud_out, friction, margin,
                jac, dj, cmat, amat, d, mv):
    """What every env's substep applies before it steps, from its state (module docstring), written
    into ctrl [n, 10], qfrc [n, nv], mud_out [n, 8], friction [n, n_contact, 3], margin [n, n_contact]
    (the same order as `env.physics_substep`: servo, mud state, mud forces, contact properties).
    jac, dj [n, 3, nv], cmat, amat [n, nv, nv], d [n, 3, 3], mv [n, nv]: work arrays (`work_arrays`),
    allocated once per batch rather than per env and substep."""
    n = qpos.shape[0]
    for e in numba.prange(n):
        _servo(qpos[e], qvel[e], body[e], limb[e], limb_qpos, joint_qpos, joint_dof, kp, kv, torque, rated,
               no_load, ahead, ctrl[e])
        _mud_state(tp[e], qvel[e], geom_xpos[e], cdof[e], subtree_com[e], mud[e], feet, chain, belly.shape[0],
                   root, h, foot_radius, jac[e], mud_out[e])
        _mud_forces(tp[e], qvel[e], geom_xpos[e], geom_xmat[e], cdof[e], subtree_com[e], m_sparse[e], m_index,
                    belly, feet, chain, root, h, link_radius, foot_radius, jac[e], dj[e], cmat[e], amat[e],
                    d[e], mv[e], qfrc[e])
        _contact(tp[e], geom_xpos[e], mud_out[e], belly, feet, friction[e], margin[e])


@numba.njit(cache=True, parallel=True)
def update_peak(qvel, cvel, subtree_com, xipos, girdle, root, peak):
    """peak [n, 2] <- max(peak, (max |qvel|, the largest girdle speed [m/s])), NaN counting as inf."""
    n = qvel.shape[0]
    for e in numba.prange(n):
        speed = 0.0
        for j in range(qvel.shape[1]):
            v = qvel[e, j]
            speed = max(speed, math.inf if math.isnan(v) else abs(v))
        fast = 0.0
        for b in girdle:
            ox = xipos[e, b, 0] - subtree_com[e, root, 0]
            oy = xipos[e, b, 1] - subtree_com[e, root, 1]
            oz = xipos[e, b, 2] - subtree_com[e, root, 2]
            wx, wy, wz = cvel[e, b, 0], cvel[e, b, 1], cvel[e, b, 2]
            vx = cvel[e, b, 3] + (wy * oz - wz * oy)
            vy = cvel[e, b, 4] + (wz * ox - wx * oz)
            vz = cvel[e, b, 5] + (wx * oy - wy * ox)
            s = math.sqrt(vx * vx + vy * vy + vz * vz)
            fast = max(fast, math.inf if math.isnan(s) else s)
        peak[e, 0] = max(peak[e, 0], speed)
        peak[e, 1] = max(peak[e, 1], fast)


def work_arrays(n: int, nv: int) -> dict:
    """`before_step`'s work arrays for n envs of nv dofs (float64 scratch), in its argument order."""
    return dict(jac=np.empty((n, 3, nv)), dj=np.empty((n, 3, nv)), cmat=np.empty((n, nv, nv)),
                amat=np.empty((n, nv, nv)), d=np.empty((n, 3, 3)), mv=np.empty((n, nv)))


def robot_tables(env) -> Robot:
    """The `Robot` tables of a `SalamanderEnv` (its indices, servos and config)."""
    from salamander_mjx.env import LIMB_AHEAD

    idx, r = env.idx, env.cfg.robot
    kp, kv, torque = (np.asarray(x, np.float64) for x in env._servo)
    return Robot(
        belly_geoms=np.asarray(idx.belly_geoms, np.int64), foot_geoms=np.asarray(idx.foot_geoms, np.int64),
        point_chain=np.asarray(idx.point_chain, np.float64), root_body=int(idx.root_body),
        girdle_bodies=np.asarray(idx.girdle_bodies, np.int64), limb_qpos=np.asarray(idx.limb_qpos, np.int64),
        joint_qpos=np.asarray(idx.joint_qpos, np.int64), joint_dof=np.asarray(idx.joint_dof, np.int64),
        kp=kp, kv=kv, torque=torque, rated_speed=float(r.servo_rated_speed),
        no_load_speed=float(r.servo_no_load_speed), limb_ahead=float(LIMB_AHEAD),
        sim_dt=float(env.cfg.sim.sim_dt), link_radius=float(C.LINK_HALF_HEIGHT),
        foot_radius=float(C.FOOT_RADIUS),
    )
