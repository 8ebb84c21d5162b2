"""Analysis helpers for notebooks and scripts: rhythm vs drive, recorded rollouts, run directories.

rhythm(params, drives)       intrinsic frequency [Hz] and amplitude of body and limb oscillators
phase_lags(params, ...)      steady-state phase lag between neighbouring body oscillators [rad]
trace(cfg, controller, ...)  one recorded rollout: joints, link positions, CPG parameters, terrain
load_run(run_dir)            a training run's config, metrics, episodes, eval (`rundir.load_run`)
train_run(out, ...)          train a preset (e.g. smoke) into `out` in this process (`training.train_run`)
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import cpg, rollout, rundir, terrain, training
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
        )

    def record(self, step):
        return (*self.snapshot(step.next), cpg.from_action(step.action), step.next.reward)


def trace(cfg: Config, controller, duration_s: float, **terrain_values) -> dict:
    """One rollout from the start line with everything recorded at each control step.

    Args:
      cfg: configuration; controller: anything `policy.load` accepts; duration_s: [s];
      **terrain_values: terrain parameters (scalars) that differ from the config.
    Returns dict of numpy arrays: time [T], joints [T, 10] joint angles [rad] (6 body, then 4
    limbs unwrapped), link_xy [T, 7, 2] link positions [m], girdle_xy [T, 2], params [T, 26]
    (physical, the CPG parameters in force; row 0 repeats row 1), terrain [T] (0 ground, 1 mud),
    reward [T] (row 0 is 0).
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
    q, links, gxy, mud = (np.concatenate([f[None, 0], o[:, 0]]) for f, o in zip(res.initial, res.records[:4]))
    params, reward = res.records[4][:, 0], res.records[5][:, 0]
    q[:, 6:] = np.unwrap(q[:, 6:], axis=0)
    return {
        "time": np.arange(len(q)) * env.dt,
        "joints": q,
        "link_xy": links,
        "girdle_xy": gxy,
        "params": np.concatenate([params[:1], params]),
        "terrain": mud.astype(np.int32),
        "reward": np.concatenate([[0.0], reward]),
        "controller": pol.name,
    }


load_run = rundir.load_run
train_run = training.train_run
