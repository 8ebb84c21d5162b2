"""Terrain sweeps: every point of a grid of mud parameters as one env, in one jitted, vmapped call.

    df = sm.sweep(cfg, "paper_ground", 20.0, mud_friction=np.linspace(0.05, 1.5, 64))

The full product of the grid is flattened to a batch of envs, cut into chunks of at most
`chunk_size` envs (all the same size, the last one padded, so one compiled function serves every
chunk), sharded over the CPU devices, and each env is rolled out from the start line for the
whole duration (reaching the target does not stop it). Per-env statistics are reduced inside the
scan, so memory grows with the number of envs, not with the number of steps.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import cpg, parallel, terrain
from salamander_mjx import config as C
from salamander_mjx.config import Config
from salamander_mjx.controller import Controller, act, as_controller
from salamander_mjx.rollout import _env  # one env (and MJX model) per config, shared with open_loop

METRICS = ("progress", "mean_speed_ground", "mean_speed_mud", "reached", "time_to_target", "time_in_mud", "bad_state")
"""Columns of every sweep: progress [m] toward the target (+y) over the rollout; mean forward (+y)
speed [m/s] over the control steps that began on ground / in mud (nan if none); reached (bool);
time_to_target [s] (nan if not reached); time_in_mud [s]; bad_state (count of exploded-state resets)."""


def check_grid(cfg: Config, grid: dict) -> dict:
    """Validate grid keywords before anything is compiled; returns {name: float64 array [k]}.

    Raises ValueError naming the parameter, the offending value and what is allowed.
    """
    fields = {f.name: f for f in dataclasses.fields(C.TerrainConfig)}
    out = {}
    for name, values in grid.items():
        if name not in fields:
            raise ValueError(f"sweep: unknown grid parameter {name!r}; allowed: {', '.join(fields)}")
        try:
            v = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"sweep: {name}={values!r}: expected a 1-D array of numbers") from None
        if v.ndim == 0:
            v = v[None]
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"sweep: {name}: expected a non-empty 1-D array, got shape {v.shape}")
        meta = fields[name].metadata
        for x in v:
            try:
                C._check_value(f"terrain.{name}", float(x), float, meta)
            except C.ConfigError as e:
                raise ValueError(f"sweep: {e}") from None
        out[name] = v
    return out


def grid_points(cfg: Config, grid: dict) -> dict:
    """The full product of `grid` as flat arrays {name: [N]} (row-major: last name varies fastest)."""
    names = list(grid)
    if not names:
        return {}
    mesh = np.meshgrid(*[grid[n] for n in names], indexing="ij")
    pts = {n: m.ravel() for n, m in zip(names, mesh)}
    start = pts.get("mud_start", np.full(mesh[0].size, cfg.terrain.mud_start))
    end = pts.get("mud_end", np.full(mesh[0].size, cfg.terrain.mud_end))
    bad = np.flatnonzero(end <= start)
    if bad.size:
        i = bad[0]
        raise ValueError(f"sweep: grid point {i} has mud_end={end[i]!r} <= mud_start={start[i]!r}; "
                         "allowed: mud_end > mud_start at every point")
    return pts


@functools.lru_cache(maxsize=16)
def _sweep_fn(cfg: Config, n_steps: int, kind: str):
    env = _env(cfg)
    dt = env.dt
    target = cfg.task.target_distance

    def one(ctrl_params, tp):
        ctrl = Controller(kind, ctrl_params, "")
        s0 = env.reset(jax.random.PRNGKey(0), tp)
        z = jnp.float32(0.0)
        acc0 = {"v_ground": z, "n_ground": z, "v_mud": z, "n_mud": z, "t_reach": jnp.float32(jnp.nan),
                "bad": z, "p_mud": jnp.zeros(cpg.N_PARAMS, jnp.float32)}

        def body(carry, i):
            s, acc = carry
            a = act(ctrl, s.obs)
            nxt = env.step(s, a)
            vy = (nxt.info["prev_xy"][1] - s.info["prev_xy"][1]) / dt
            ok = nxt.info["bad_state"] == 0
            mud = (s.obs[1] > 0.5) & ok
            ground = (s.obs[0] > 0.5) & ok
            t_now = (i + 1).astype(jnp.float32) * dt
            just = jnp.isnan(acc["t_reach"]) & (nxt.info["prev_xy"][1] >= target)
            acc = {"v_ground": acc["v_ground"] + jnp.where(ground, vy, 0.0), "n_ground": acc["n_ground"] + ground,
                   "v_mud": acc["v_mud"] + jnp.where(mud, vy, 0.0), "n_mud": acc["n_mud"] + mud,
                   "t_reach": jnp.where(just, t_now, acc["t_reach"]), "bad": acc["bad"] + (1.0 - ok),
                   "p_mud": acc["p_mud"] + jnp.where(mud, cpg.from_action(a), 0.0)}
            return (nxt, acc), None

        (s, acc), _ = jax.lax.scan(body, (s0, acc0), jnp.arange(n_steps))
        acc["progress"] = s.info["prev_xy"][1] - s0.info["prev_xy"][1]
        return acc

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def sweep(cfg: Config, controller, duration_s: float, *, chunk_size: int = 256, **grid):
    """Roll out `controller` at every point of the product of `grid`; one row per point.

    Args:
      cfg: configuration (terrain values not in the grid, timing, task).
      controller: CPG parameters [26], "paper_ground" / "paper_mud", a run directory, a checkpoint
        .npz, actor weights or a `Controller` (see `salamander_mjx.controller`).
      duration_s: rollout length [s] (rounded to whole control steps, at least one).
      chunk_size: most envs per compiled call (bounds memory); rounded up to the device count.
      **grid: terrain parameter names (fields of `TerrainConfig`) with 1-D arrays of values.
    Returns:
      pandas DataFrame: a column per grid parameter, the `METRICS` columns and, for every CPG
      parameter, `mud_<name>`: its mean over the steps spent in mud (physical units; nan if the
      robot never reached the mud).
    Raises:
      ValueError: bad grid names or values, bad controller, bad duration (before any compile).
    """
    import pandas as pd

    if not np.isfinite(duration_s) or duration_s <= 0:
        raise ValueError(f"sweep: duration_s={float(duration_s)!r}: allowed: a finite number of seconds > 0")
    if int(chunk_size) < 1:
        raise ValueError(f"sweep: chunk_size={chunk_size!r}: allowed: an integer >= 1")
    ctrl = as_controller(controller)
    pts = grid_points(cfg, check_grid(cfg, grid))
    n = len(next(iter(pts.values()))) if pts else 1
    n_steps = max(1, int(round(duration_s / (cfg.n_substeps * cfg.sim.sim_dt))))
    n_dev = jax.device_count()
    size = -(-min(int(chunk_size), n) // n_dev) * n_dev
    base = terrain.TerrainParams.from_config(cfg.terrain)
    fn = _sweep_fn(cfg, n_steps, ctrl.kind)
    parts = []
    for lo in range(0, n, size):
        idx = np.minimum(np.arange(lo, lo + size), n - 1)  # pad the last chunk with its last point
        tp = base.batched(size, **{k: jnp.asarray(v[idx], jnp.float32) for k, v in pts.items()})
        out = fn(ctrl.params, parallel.shard_envs(tp))
        parts.append(jax.tree.map(lambda x: np.asarray(x)[: min(size, n - lo)], out))
    r = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    dt = cfg.n_substeps * cfg.sim.sim_dt
    with np.errstate(invalid="ignore", divide="ignore"):
        cols = {k: v for k, v in pts.items()}
        cols.update({
            "progress": r["progress"],
            "mean_speed_ground": np.where(r["n_ground"] > 0, r["v_ground"] / r["n_ground"], np.nan),
            "mean_speed_mud": np.where(r["n_mud"] > 0, r["v_mud"] / r["n_mud"], np.nan),
            "reached": ~np.isnan(r["t_reach"]),
            "time_to_target": r["t_reach"],
            "time_in_mud": r["n_mud"] * dt,
            "bad_state": r["bad"].astype(np.int64),
        })
        pm = np.where(r["n_mud"][:, None] > 0, r["p_mud"] / r["n_mud"][:, None], np.nan)
    for j, name in enumerate(cpg.PARAM_NAMES):
        cols[f"mud_{name}"] = pm[:, j]
    df = pd.DataFrame(cols)
    df.attrs.update({"controller": ctrl.name, "duration_s": n_steps * dt, "grid": list(pts)})
    return df


def parse_range(text: str) -> np.ndarray:
    """'start:stop:num' (inclusive linspace) or 'v1,v2,...' -> array; ValueError if malformed."""
    try:
        if ":" in text:
            a, b, k = text.split(":")
            k = int(k)
            if k < 1:
                raise ValueError
            return np.linspace(float(a), float(b), k)
        return np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise ValueError(f"grid value {text!r}: expected start:stop:num (e.g. 0.05:1.5:64) or v1,v2,...") from None


__all__ = ["METRICS", "check_grid", "grid_points", "parse_range", "sweep"]
