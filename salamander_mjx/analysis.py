"""Analysis helpers for notebooks and scripts: rhythm vs drive, recorded rollouts, run directories.

rhythm(params, drives)       intrinsic frequency [Hz] and amplitude of body and limb oscillators
phase_lags(params, ...)      steady-state phase lag between neighbouring body oscillators [rad]
trace(cfg, controller, ...)  one recorded rollout: joints, link positions, CPG parameters, terrain
servo_load(cfg, ctrls, ...)  in mud: speed, servo torque and how often it sits at its limit
perturbation_growth(cfg, ...) how fast a tiny change of the start pose grows under a fixed gait
load_run(run_dir)            a training run's config, metrics, episodes, eval (`rundir.load_run`)
train_run(out, ...)          train a preset (e.g. smoke) into `out` in this process (DDPG through `learners`)
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import constants, cpg, rollout, rundir, servo, terrain
from salamander_mjx import env as env_lib
from salamander_mjx import policy as policy_lib
from salamander_mjx.config import CPGConfig, Config


def rhythm(params, drives, cfg: CPGConfig | None = None) -> dict:
    """Intrinsic frequency nu [Hz] and target amplitude R [rad-ish, before eps scaling] of the body
    and limb oscillators for each drive in `drives` [k], other parameters from `params` [26]
    (saturation included). Returns dict of arrays [k]: nu_body, nu_limb, R_body, R_limb."""
    cfg = cfg or CPGConfig()
    p = np.tile(np.asarray(params, np.float32), (len(drives), 1))
    p[:, cpg.PARAM_NAMES.index("drive")] = drives
    u = jax.vmap(lambda q: cpg.unpack(q, cfg))(jnp.asarray(p))
    nu, R = np.asarray(u.nu), np.asarray(u.R)
    return {
        "drive": np.asarray(drives, float),
        "nu_body": nu[:, 0],
        "nu_limb": nu[:, -1],
        "R_body": R[:, 0],
        "R_limb": R[:, -1],
    }


def phase_lags(params, duration_s: float = 20.0, dt_s: float = 0.005, cfg: CPGConfig | None = None):
    """Mean phase of each left body oscillator behind the first one over the last quarter of an
    open-loop run [rad], [8] (0 for the head oscillator), and the limb-minus-body-rhythm phase
    drift rate [rad/s] (0 when limbs and body lock)."""
    t, ph = cpg.simulate_phases(params, duration_s, dt_s, cfg)
    tail = ph[len(t) * 3 // 4 :]
    left = tail[:, :8]
    lags = (left[:, :1] - left).mean(axis=0)
    drift = np.polyfit(t[len(t) * 3 // 4 :], tail[:, 16] - tail[:, 0], 1)[0]
    return lags, float(drift)


class _TraceRecord(NamedTuple):
    """Recorder of `trace` (hashable by value: equal index sets share one compile)."""

    joint_qpos: tuple
    link_bodies: tuple

    def snapshot(self, s):
        d = s.pipeline_state
        return (
            d.qpos[:, np.asarray(self.joint_qpos)],
            d.xpos[:, np.asarray(self.link_bodies), :2],
            env_lib.girdle_xy(s.obs),
            env_lib.in_mud(s.obs),
            d.qpos,
        )

    def record(self, step):
        return (*self.snapshot(step.next), cpg.from_action(step.action), step.next.reward)


_N_SNAPSHOT = 5  # fields of _TraceRecord.snapshot


def trace(cfg: Config, controller, duration_s: float, **terrain_values) -> dict:
    """One rollout from the start line with everything recorded at each control step.

    Args:
      cfg: configuration; controller: anything `policy.load` accepts; duration_s: [s];
      **terrain_values: terrain parameters (scalars) that differ from the config.
    Returns dict of numpy arrays: time [T], joints [T, 10] joint angles [rad] (6 body, then 4
    limbs cumulative: MuJoCo's hinge angles are not wrapped, and a limb turns more than pi per 1 s
    control step, so unwrapping the samples would alias them), link_xy [T, 7, 2] link positions [m],
    girdle_xy [T, 2], params [T, 26]
    (physical, the CPG parameters in force; row 0 repeats row 1), terrain [T] (0 ground, 1 mud),
    reward [T] (row 0 is 0), qpos [T, nq] (the whole state's positions, for `render.frames`).
    """
    pol = policy_lib.load(controller)
    env = rollout.env_for(cfg)
    tp = terrain.TerrainParams.from_config(cfg.terrain)
    tp = tp.replace(**{k: jnp.float32(v) for k, v in terrain_values.items()}).batched(1)
    rec = _TraceRecord(tuple(int(i) for i in env.idx.joint_qpos), tuple(int(i) for i in env.idx.link_bodies))
    res = rollout.run(
        env,
        pol,
        rollout.n_steps_for(env, duration_s),
        terrain_params=tp,
        record=rec.record,
        initial=rec.snapshot,
    )
    q, links, gxy, mud, qpos = (
        np.concatenate([f[None, 0], o[:, 0]]) for f, o in zip(res.initial, res.records[:_N_SNAPSHOT])
    )
    params, reward = res.records[_N_SNAPSHOT][:, 0], res.records[_N_SNAPSHOT + 1][:, 0]
    return {
        "time": np.arange(len(q)) * env.dt,
        "joints": q,
        "link_xy": links,
        "girdle_xy": gxy,
        "params": np.concatenate([params[:1], params]),
        "terrain": mud.astype(np.int32),
        "qpos": qpos,
        "reward": np.concatenate([[0.0], reward]),
        "controller": pol.name,
    }


class _ServoRecord(NamedTuple):
    root_z: int  # qpos index of the head link's height
    feet: tuple  # geom ids of the feet
    joint_dof: tuple  # dof index of each actuated joint (actuator order: 6 body, then 4 limbs)

    def record(self, step):
        d = step.next.pipeline_state
        below = d.geom_xpos[:, jnp.asarray(self.feet), 2] < constants.FOOT_RADIUS  # [N, 4] in the mud
        structure = 1.0 - d.userdata[:, :4]  # the mud's structure under each foot (terrain.mud_state)
        return (
            d.actuator_force,
            d.qvel[:, jnp.asarray(self.joint_dof)],
            env_lib.girdle_xy(step.next.obs)[:, 1] - env_lib.girdle_xy(step.state.obs)[:, 1],
            d.qpos[:, self.root_z],
            env_lib.in_mud(step.state.obs)
            & env_lib.in_mud(step.next.obs)
            & step.alive
            & ~(step.next.done > 0),
            jnp.sum(jnp.where(below, structure, 0.0), axis=1),
            jnp.sum(below, axis=1),
        )


def _at_torque_limit(cfg: Config, force, speed):
    """[.., joints] bool: |torque| >= 98 % of the group's limit (robot.body_torque for the body
    joints, robot.limb_torque for the limbs), or of what the torque-speed envelope (`servo`)
    leaves at the joint's speed where the servo drives the way it turns."""
    n_body = constants.N_BODY_JOINTS
    r = cfg.robot
    limit = np.array([r.body_torque] * n_body + [r.limb_torque] * (force.shape[-1] - n_body))
    with np.errstate(invalid="ignore", divide="ignore"):
        if r.servo_no_load_speed > 0:  # where the joint turns the way the torque acts: the envelope
            available = servo.available_torque(speed, limit, r.servo_rated_speed, r.servo_no_load_speed)
            limit = np.where(force * speed > 0, np.asarray(available), limit)
        return np.abs(force) >= 0.98 * limit


def servo_load(
    cfg: Config, controllers, duration_s: float, *, settle_s: float = 10.0, keys=None, **terrain_values
):
    """How hard the servos work in mud: a physics audit of the terrain under given controllers.

    Rolls `controllers` out from the start line on paired starts (as `rollout.run`) and samples the
    actuators at the end of every control step that starts and ends in mud, after `settle_s`.

    Args:
      cfg: configuration (its robot's torque limits are the limits tested).
      controllers: one controller or a sequence (anything `policy.load` accepts, e.g.
        `policy.fixed(p)`, `policy.by_terrain(g, m)`, "best_switch"); each runs on every start.
      duration_s: rollout length [s]; settle_s: samples before this time are dropped [s].
      keys: reset keys [n, 2] (default: one env, PRNGKey(0)).
      **terrain_values: terrain parameters that differ from the config, scalars (e.g.
        mud_start=-1e3, mud_end=1e3 for mud everywhere).
    Returns dict of numpy arrays, one value per controller and start [k, n]: mud_speed [m/s]
    (girdle midpoint along +y over the sampled steps), mud_time [s] (time sampled),
    body_saturated / limb_saturated (fraction of samples with |torque| >= 98 % of the group's
    limit, robot.body_torque / robot.limb_torque, or of what the torque-speed envelope leaves at
    the joint's speed where the servo drives the way it turns, `servo`), body_torque /
    limb_torque (mean |torque| [N m]), root_height (mean height of the head link's centre [m];
    the mud surface is z = 0),
    foot_structure (mean structure lambda of the mud under the feet that are in it, 1 intact, 0
    liquefied: `terrain.mud_state`).
    NaN where a run has no sample in mud.
    """
    ctrls = [
        policy_lib.load(c) for c in (controllers if isinstance(controllers, (list, tuple)) else [controllers])
    ]
    env = rollout.env_for(cfg)
    n_steps = rollout.n_steps_for(env, duration_s)
    first = int(round(settle_s / env.dt))
    if not 0 <= first < n_steps:
        raise ValueError(f"servo_load: settle_s={settle_s} leaves no samples in duration_s={duration_s}")
    n = 1 if keys is None else int(np.shape(keys)[0])
    tp = terrain.TerrainParams.from_config(cfg.terrain).batched(n, **terrain_values)
    res = rollout.run(
        env,
        tuple(ctrls),
        n_steps,
        keys=keys,
        terrain_params=tp,
        record=_ServoRecord(
            int(env.idx.root_qpos) + 2,
            tuple(int(g) for g in env.idx.foot_geoms),
            tuple(int(i) for i in env.idx.joint_dof),
        ).record,
    )
    force, speed, dy, z, mud, structure_sum, feet_in = res.records  # [T, k n, ...]
    mask = mud.astype(bool) & (np.arange(n_steps) >= first)[:, None]
    count = mask.sum(axis=0)
    n_body = constants.N_BODY_JOINTS
    at_limit = _at_torque_limit(cfg, force, speed)
    with np.errstate(invalid="ignore", divide="ignore"):

        def mean(x):  # [T, N] -> [N], over the sampled steps
            return np.where(count > 0, (x * mask).sum(axis=0) / count, np.nan)

        dy = np.where(mask, dy, 0.0)
        out = {
            "mud_speed": np.where(count > 0, dy.sum(axis=0) / (count * env.dt), np.nan),
            "mud_time": count * env.dt,
            "body_saturated": mean(at_limit[..., :n_body].mean(axis=-1)),
            "limb_saturated": mean(at_limit[..., n_body:].mean(axis=-1)),
            "body_torque": mean(np.abs(force[..., :n_body]).mean(axis=-1)),
            "limb_torque": mean(np.abs(force[..., n_body:]).mean(axis=-1)),
            "root_height": mean(z),
            "foot_structure": np.where(
                (feet_in * mask).sum(axis=0) > 0,
                (structure_sum * mask).sum(axis=0) / (feet_in * mask).sum(axis=0),
                np.nan,
            ),
        }
    return {k: v.reshape(len(ctrls), n) for k, v in out.items()}


load_run = rundir.load_run


def train_run(out, config: str = "smoke", overrides=(), progress: bool = False):
    """Train DDPG on `config` (a preset name) into `out` in this process and return the run
    directory; a finished run already there (eval.json) is returned as is, a stopped one is
    resumed (`learners.make("ddpg", cfg).train`). For notebooks:
    `analysis.train_run("../runs/notebook_smoke")` from notebooks/ lands in the repository's runs/."""
    import pathlib

    from salamander_mjx import config as C
    from salamander_mjx import learners

    cfg = C.load_config(config, list(overrides))
    learners.make("ddpg", cfg).train(cfg.seed, out, progress=progress)
    return pathlib.Path(out)


def perturbation_growth(
    cfg: Config, params, duration_s: float = 5.0, eps: float = 1e-6, **terrain_values
) -> dict:
    """How fast a tiny perturbation of the start state grows under one fixed gait.

    A reference env and 12 copies of it, each with one body joint's start angle moved by +eps or
    -eps [rad], walk `params` [26] from the same start (one reset key) for `duration_s` [s], in one
    batch. The divergence of each copy from the reference is recorded after every control step
    (choose `sim.ctrl_dt` for the time resolution; a fixed gait's physics does not depend on it).

    Returns dict: time [T] (s), divergence [12, T] (max |qpos - qpos_ref| over the generalized
    coordinates, m or rad), progress [13] (girdle-midpoint y gained, m; reference first),
    progress_spread (max - min of progress over all 13, relative to the reference's |progress|),
    growth_per_s (log10 of the median divergence's growth per second, fitted over the time before
    it first exceeds 1e-3, or over the whole run if it never does; NaN if it is flat at rounding).
    """
    env = rollout.env_for(cfg)
    joints = np.arange(len(constants.BODY_JOINT_NAMES))
    n = 1 + 2 * len(joints)
    tp = terrain.TerrainParams.from_config(cfg.terrain).batched(n, **terrain_values)
    s = jax.jit(jax.vmap(env.reset))(jnp.broadcast_to(jax.random.PRNGKey(0), (n, 2)), tp)
    q0 = s.pipeline_state.qpos
    adr = env.idx.body_qpos
    delta = np.zeros(q0.shape, np.float32)
    for k in joints:
        delta[1 + 2 * k, adr[k]], delta[2 + 2 * k, adr[k]] = eps, -eps
    s = s.replace(pipeline_state=s.pipeline_state.replace(qpos=q0 + delta))
    action = jnp.broadcast_to(cpg.to_action(jnp.asarray(params, jnp.float32)), (n, cpg.N_PARAMS))
    n_steps = rollout.n_steps_for(env, duration_s)

    def body(state, _):
        nxt = env.step_batch(state, action)
        return nxt, nxt.pipeline_state.qpos

    y0 = env_lib.girdle_y(s.obs)
    last, qs = jax.jit(lambda s0: jax.lax.scan(body, s0, None, length=n_steps))(s)
    qs = np.asarray(qs)  # [T, n, nq]
    div = np.abs(qs[:, 1:] - qs[:, :1]).max(axis=-1).T  # [12, T]
    progress = np.asarray(env_lib.girdle_y(last.obs) - y0)
    t = np.arange(1, n_steps + 1) * env.dt
    med = np.median(div, axis=0)
    above = np.nonzero(med > 1e-3)[0]
    stop = above[0] if len(above) else len(t)
    ok = med[:stop] > 0
    fit = np.polyfit(t[:stop][ok], np.log10(med[:stop][ok]), 1)[0] if ok.sum() >= 2 else np.nan
    return {
        "time": t,
        "divergence": div,
        "progress": progress,
        "progress_spread": float(np.ptp(progress) / max(abs(float(progress[0])), 1e-9)),
        "growth_per_s": float(fit),
    }
