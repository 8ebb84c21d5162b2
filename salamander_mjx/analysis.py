"""Analysis helpers for notebooks and scripts: rhythm vs drive, recorded rollouts, run directories.

  rhythm(params, drives)       intrinsic frequency [Hz] and amplitude of body and limb oscillators
  phase_lags(params, ...)      steady-state phase lag between neighbouring body oscillators [rad]
  trace(cfg, controller, ...)  one recorded rollout: joints, link positions, CPG parameters, terrain
  load_run(run_dir)            a training run's config, metrics, episodes, eval as Python/pandas
  train_run(out, ...)          start `python -m experiments.train` (e.g. the smoke config) and wait
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import cpg, terrain
from salamander_mjx.config import CPGConfig, Config
from salamander_mjx.controller import act, as_controller

ROOT = pathlib.Path(__file__).resolve().parent.parent


def rhythm(params, drives, cfg: CPGConfig | None = None) -> dict:
    """Intrinsic frequency nu [Hz] and target amplitude R [rad-ish, before eps scaling] of the body
    and limb oscillators for each drive in `drives` [k], other parameters from `params` [26]
    (saturation included). Returns dict of arrays [k]: nu_body, nu_limb, R_body, R_limb."""
    cfg = cfg or CPGConfig()
    p = np.tile(np.asarray(params, np.float32), (len(drives), 1))
    p[:, cpg.PARAM_NAMES.index("drive")] = drives
    u = jax.vmap(lambda q: cpg.unpack(q, cfg))(jnp.asarray(p))
    nu, R = np.asarray(u.nu), np.asarray(u.R)
    return {"drive": np.asarray(drives, float), "nu_body": nu[:, 0], "nu_limb": nu[:, -1],
            "R_body": R[:, 0], "R_limb": R[:, -1]}


def phase_lags(params, duration_s: float = 20.0, dt_s: float = 0.005, cfg: CPGConfig | None = None):
    """Mean phase of each left body oscillator behind the first one over the last quarter of an
    open-loop run [rad], [8] (0 for the head oscillator), and the limb-minus-body-rhythm phase
    drift rate [rad/s] (0 when limbs and body lock)."""
    t, ph = cpg.simulate_phases(params, duration_s, dt_s, cfg)
    tail = ph[len(t) * 3 // 4:]
    left = tail[:, :8]
    lags = (left[:, :1] - left).mean(axis=0)
    drift = np.polyfit(t[len(t) * 3 // 4:], tail[:, 16] - tail[:, 0], 1)[0]
    return lags, float(drift)


def trace(cfg: Config, controller, duration_s: float, **terrain_values) -> dict:
    """One rollout from the start line with everything recorded at each control step.

    Args:
      cfg: configuration; controller: anything `as_controller` accepts; duration_s: [s];
      **terrain_values: terrain parameters (scalars) that differ from the config.
    Returns dict of numpy arrays: time [T], joints [T, 10] joint angles [rad] (6 body, then 4
    limbs unwrapped), link_xy [T, 7, 2] link positions [m], girdle_xy [T, 2], params [T, 26]
    (physical, the CPG parameters in force; row 0 repeats row 1), terrain [T] (0 ground, 1 mud),
    reward [T] (row 0 is 0).
    """
    from salamander_mjx.rollout import _env

    ctrl = as_controller(controller)
    env = _env(cfg)
    tp = terrain.TerrainParams.from_config(cfg.terrain)
    tp = tp.replace(**{k: jnp.float32(v) for k, v in terrain_values.items()})
    n_steps = max(1, int(round(duration_s / env.dt)))
    idx = env.idx

    def run(params, tp):
        from salamander_mjx.controller import Controller

        c = Controller(ctrl.kind, params, "")
        s0 = env.reset(jax.random.PRNGKey(0), tp)

        def rec(s):
            d = s.pipeline_state
            return d.qpos[idx.joint_qpos], d.xpos[idx.link_bodies, :2], s.info["prev_xy"], s.obs[1]

        def body(s, _):
            a = act(c, s.obs)
            s = env.step(s, a)
            return s, (*rec(s), cpg.from_action(a), s.reward)

        _, out = jax.lax.scan(body, s0, None, length=n_steps)
        first = rec(s0)
        return [jnp.concatenate([f[None], o]) for f, o in zip(first, out[:4])] + list(out[4:])

    q, links, gxy, mud, params, reward = (np.asarray(x) for x in jax.jit(run)(ctrl.params, tp))
    q = q.copy()
    q[:, 6:] = np.unwrap(q[:, 6:], axis=0)
    return {"time": np.arange(n_steps + 1) * env.dt, "joints": q, "link_xy": links, "girdle_xy": gxy,
            "params": np.concatenate([params[:1], params]), "terrain": (mud > 0.5).astype(np.int32),
            "reward": np.concatenate([[0.0], reward]), "controller": ctrl.name}


def load_run(run_dir) -> dict:
    """A training run directory as data: config (dict), metrics and episodes (pandas DataFrames),
    pretrain_loss (list), eval (dict or None if the run has not finished)."""
    import pandas as pd
    import yaml

    run = pathlib.Path(run_dir)
    if not (run / "config.yaml").is_file():
        raise ValueError(f"load_run: {run} is not a run directory (no config.yaml)")
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines() if x.strip()] \
        if (run / "metrics.jsonl").is_file() else []
    eps = json.loads((run / "episodes.json").read_text()) if (run / "episodes.json").is_file() else []
    ev = json.loads((run / "eval.json").read_text()) if (run / "eval.json").is_file() else None
    pre = json.loads((run / "pretrain_loss.json").read_text()) if (run / "pretrain_loss.json").is_file() else []
    return {"dir": run, "config": yaml.safe_load((run / "config.yaml").read_text()),
            "metrics": pd.DataFrame(rows), "episodes": pd.DataFrame(eps), "eval": ev, "pretrain_loss": pre}


def train_run(out, config: str = "smoke", overrides=(), timeout_s: float = 3600.0) -> pathlib.Path:
    """Run `python -m experiments.train --config CONFIG --out OUT [overrides]` to completion in a
    subprocess (its own JAX settings) and return the run directory; an existing finished run at
    `out` (with eval.json) is returned as is. Raises RuntimeError with the tail of its output."""
    out = pathlib.Path(out)
    if (out / "eval.json").is_file():
        return out
    cmd = [sys.executable, "-m", "experiments.train", "--config", config, "--out", str(out), *overrides]
    if (out / "checkpoints" / "LATEST").is_file():
        cmd = [sys.executable, "-m", "experiments.train", "--resume", str(out)]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s, env=dict(os.environ))
    if p.returncode != 0:
        raise RuntimeError(f"train_run: {' '.join(cmd)} exited {p.returncode}:\n{p.stderr[-2000:]}")
    return out
