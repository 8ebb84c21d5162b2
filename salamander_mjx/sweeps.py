"""Terrain sweeps: every point of a grid of mud parameters as one env, in one jitted, vmapped call.

    df = sm.sweep(cfg, "paper_ground", 20.0, mud_friction=np.linspace(0.05, 1.5, 64))

The full product of the grid is flattened to a batch of envs, cut into chunks of at most
`chunk_size` envs (all the same size, the last one padded, so one compiled function serves every
chunk), and each env is rolled out from the start line for the whole duration (reaching the
target does not stop it) by the rollout engine (`rollout.run`) with a reducer: per-env statistics
are summed inside the scan, so memory grows with the number of envs, not with the steps.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import config as C
from salamander_mjx import cpg, parallel, rollout, terrain
from salamander_mjx import env as env_lib
from salamander_mjx import policy as policy_lib
from salamander_mjx.config import Config

def metrics(kinds=("ground", "mud")) -> tuple[str, ...]:
    """Columns of every sweep on an env with terrain `kinds` (`task.terrain_kinds`): progress [m]
    toward the target (+y) over the rollout; mean_speed_K, the mean forward (+y) speed [m/s] over
    the control steps that began on each kind K (nan if none); reached (bool); time_to_target [s]
    (nan if not reached); time_in_K [s] for each kind past ground; bad_state (count of
    exploded-state resets)."""
    return (
        "progress",
        *(f"mean_speed_{k}" for k in kinds),
        "reached",
        "time_to_target",
        *(f"time_in_{k}" for k in kinds[1:]),
        "bad_state",
    )


METRICS = metrics()
"""`metrics()` of the default terrain kinds (ground, mud)."""


def check_grid(cfg: Config, grid: dict) -> dict:
    """Validate grid keywords before anything is compiled; returns {name: float64 array [k]}.

    Raises ValueError naming the parameter, the offending value and what is allowed.
    """
    fields = {f.name: f for f in dataclasses.fields(C.TerrainConfig)}
    out = {}
    for name, values in grid.items():
        if name not in fields:
            raise ValueError(
                f"sweep: unknown grid parameter {name!r}; allowed: {', '.join(terrain.PER_ENV_FIELDS)}"
            )
        try:
            terrain.check_per_env([name])
        except ValueError as e:
            raise ValueError(f"sweep: {e}") from None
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
        raise ValueError(
            f"sweep: grid point {i} has mud_end={float(end[i])!r} <= mud_start={float(start[i])!r}; "
            "allowed: mud_end > mud_start at every point"
        )
    n = mesh[0].size
    intact = pts.get("mud_foot_depth_intact", np.full(n, cfg.terrain.mud_foot_depth_intact))
    liquid = pts.get("mud_foot_depth_liquid", np.full(n, cfg.terrain.mud_foot_depth_liquid))
    bad = np.flatnonzero(liquid < intact)
    if bad.size:
        i = bad[0]
        raise ValueError(
            f"sweep: grid point {i} has mud_foot_depth_liquid={float(liquid[i])!r} < mud_foot_depth_intact="
            f"{float(intact[i])!r}; allowed: mud_foot_depth_liquid >= mud_foot_depth_intact at every point"
        )
    return pts


class _Stats(NamedTuple):
    """The reducer of a sweep: per-env running sums over the whole rollout (ends ignored: an env
    that reaches the target keeps walking). A NamedTuple, so equal settings share one compile."""

    dt: float  # control interval [s]
    target: float  # target distance [m]
    kinds: tuple  # terrain kinds in slot order (`env.terrain_kinds`)

    def init(self, s0):
        z = jnp.zeros(s0.done.shape, jnp.float32)
        y0 = env_lib.girdle_y(s0.obs)
        acc = {}
        for k in self.kinds:
            acc.update({f"v_{k}": z, f"n_{k}": z})
        acc.update({"t_reach": jnp.full_like(z, jnp.nan), "bad": z})
        for k in self.kinds[1:]:  # the mean CPG parameters past firm ground
            acc[f"p_{k}"] = jnp.zeros(s0.done.shape + (cpg.N_PARAMS,), jnp.float32)
        return {**acc, "y0": y0, "y": y0}

    def update(self, acc, step):
        s, nxt = step.state, step.next
        y_next = env_lib.girdle_y(nxt.obs)
        vy = (y_next - env_lib.girdle_y(s.obs)) / self.dt
        ok = nxt.info["bad_state"] == 0
        t_now = (step.t + 1).astype(jnp.float32) * self.dt
        just = jnp.isnan(acc["t_reach"]) & (y_next >= self.target)
        new = {"t_reach": jnp.where(just, t_now, acc["t_reach"]), "bad": acc["bad"] + (1.0 - ok)}
        params = cpg.from_action(step.action)  # [n, 26] physical, once for every kind
        for slot, k in enumerate(self.kinds):
            on = env_lib.on_terrain(s.obs, slot) & ok
            new[f"v_{k}"] = acc[f"v_{k}"] + jnp.where(on, vy, 0.0)
            new[f"n_{k}"] = acc[f"n_{k}"] + on
            if slot:
                new[f"p_{k}"] = acc[f"p_{k}"] + jnp.where(on[:, None], params, 0.0)
        return {**new, "y0": acc["y0"], "y": y_next}


def sweep(cfg: Config, controller, duration_s: float, *, chunk_size: int = 256, **grid):
    """Roll out `controller` at every point of the product of `grid`; one row per point.

    Args:
      cfg: configuration (terrain values not in the grid, timing, task).
      controller: anything `policy.load` accepts: CPG parameters [26], "paper_ground" /
        "paper_mud" / "paper_switch", a run directory, a checkpoint .npz, actor weights, a `Policy`.
      duration_s: rollout length [s] (rounded to whole control steps, at least one).
      chunk_size: most envs per compiled call (bounds memory); rounded up to the device count.
      **grid: terrain parameter names (fields of `TerrainConfig`) with 1-D arrays of values.
    Returns:
      pandas DataFrame: a column per grid parameter, the `metrics(env.terrain_kinds)` columns
      (`METRICS` at the default kinds) and, for every terrain kind K past ground and every CPG
      parameter, `K_<name>` (e.g. `mud_drive`): its mean over the steps spent on that kind
      (physical units; nan if the robot never reached it).
    Raises:
      ValueError: bad grid names or values, bad controller, bad duration (before any compile).
    """
    import pandas as pd

    if not np.isfinite(duration_s) or duration_s <= 0:
        raise ValueError(f"sweep: duration_s={float(duration_s)!r}: allowed: a finite number of seconds > 0")
    if int(chunk_size) < 1:
        raise ValueError(f"sweep: chunk_size={chunk_size!r}: allowed: an integer >= 1")
    pol = policy_lib.load(controller)
    pts = grid_points(cfg, check_grid(cfg, grid))
    n = len(next(iter(pts.values()))) if pts else 1
    env = rollout.env_for(cfg)
    n_steps = rollout.n_steps_for(env, duration_s)
    size = parallel.padded_size(min(int(chunk_size), n))
    base = terrain.TerrainParams.from_config(cfg.terrain)
    kinds = env.terrain_kinds
    stats = _Stats(env.dt, cfg.task.target_distance, kinds)
    parts = []
    for lo in range(0, n, size):
        idx = np.minimum(np.arange(lo, lo + size), n - 1)  # pad the last chunk with its last point
        tp = base.batched(size, **{k: jnp.asarray(v[idx], jnp.float32) for k, v in pts.items()})
        out = rollout.run(env, pol, n_steps, terrain_params=tp, reduce=(stats.init, stats.update)).summary
        parts.append(jax.tree.map(lambda x: x[: min(size, n - lo)], out))
    r = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    dt = env.dt
    r["progress"] = r["y"] - r["y0"]
    with np.errstate(invalid="ignore", divide="ignore"):
        cols = {k: v for k, v in pts.items()}
        cols["progress"] = r["progress"]
        for k in kinds:
            cols[f"mean_speed_{k}"] = np.where(r[f"n_{k}"] > 0, r[f"v_{k}"] / r[f"n_{k}"], np.nan)
        cols.update({"reached": ~np.isnan(r["t_reach"]), "time_to_target": r["t_reach"]})
        for k in kinds[1:]:
            cols[f"time_in_{k}"] = r[f"n_{k}"] * dt
        cols["bad_state"] = r["bad"].astype(np.int64)
        for k in kinds[1:]:
            pm = np.where(r[f"n_{k}"][:, None] > 0, r[f"p_{k}"] / r[f"n_{k}"][:, None], np.nan)
            cols.update({f"{k}_{name}": pm[:, j] for j, name in enumerate(cpg.PARAM_NAMES)})
    df = pd.DataFrame(cols)
    df.attrs.update({"controller": pol.name, "duration_s": n_steps * dt, "grid": list(pts)})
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
        raise ValueError(
            f"grid value {text!r}: expected start:stop:num (e.g. 0.05:1.5:64) or v1,v2,..."
        ) from None


__all__ = ["METRICS", "check_grid", "grid_points", "parse_range", "sweep"]
