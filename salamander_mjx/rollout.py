"""Open-loop rollouts of a fixed CPG gait, many envs (e.g. one mud friction each) in one call."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import cpg, parallel, terrain
from salamander_mjx.config import Config
from salamander_mjx.env import SalamanderEnv


@functools.lru_cache(maxsize=8)
def _env(cfg: Config) -> SalamanderEnv:
    return SalamanderEnv(cfg)


@functools.lru_cache(maxsize=32)
def _rollout_fn(cfg: Config, n_steps: int):
    env = _env(cfg)

    def run(action, tp):
        def one(a, tpi):
            s0 = env.reset(jax.random.PRNGKey(0), tpi)

            def body(s, _):
                s = env.step(s, a)
                return s, (s.info["prev_xy"], s.metrics["in_mud"], s.info["bad_state"])

            _, (xy, mud, bad) = jax.lax.scan(body, s0, None, length=n_steps)
            xy = jnp.concatenate([s0.info["prev_xy"][None], xy])
            mud = jnp.concatenate([s0.metrics["in_mud"][None], mud])
            return xy, mud, bad

        return jax.vmap(one)(action, tp)

    return jax.jit(run)


def open_loop(cfg: Config, params, duration_s: float, mud_friction=None, **terrain_values):
    """Run a fixed CPG gait from the start line, one env per terrain value, in one batched call.

    Args:
      cfg: configuration (terrain defaults, timing).
      params: physical CPG parameters [26] (one gait for all envs) or [N, 26].
      duration_s: rollout length [s] (rounded to whole control steps).
      mud_friction: None (config value, one env) or an array [N]: one env each.
      **terrain_values: other terrain parameters as arrays [N] or scalars (names of TerrainConfig).
    Returns:
      dict of numpy arrays: time [T], xy [N, T, 2] girdle midpoint, terrain [N, T] (0 ground,
      1 mud), progress [N] metres gained toward the target (+y), bad_state [N] count of resets.
    """
    if mud_friction is not None:
        terrain_values["mud_friction"] = mud_friction
    sizes = {np.size(v) for v in terrain_values.values() if np.ndim(v) > 0}
    params = np.asarray(params, np.float32)
    if params.ndim == 2:
        sizes.add(params.shape[0])
    if len(sizes) > 1:
        raise ValueError(f"open_loop: batched inputs disagree on the number of envs: {sorted(sizes)}")
    n = sizes.pop() if sizes else 1
    if params.shape[-1] != cpg.N_PARAMS:
        raise ValueError(f"open_loop: params has shape {params.shape}, expected [26] or [N, 26]")
    n_steps = max(1, int(round(duration_s / (cfg.n_substeps * cfg.sim.sim_dt))))
    # Pad the batch to a multiple of the device count and shard it (one CPU device per core).
    n_dev = jax.device_count()
    n_pad = -(-n // n_dev) * n_dev
    pad = lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], n_pad - n, axis=0)]) if n_pad > n else x  # noqa: E731
    tp = jax.tree.map(pad, terrain.TerrainParams.from_config(cfg.terrain).batched(n, **terrain_values))
    action = pad(jnp.broadcast_to(cpg.to_action(params), (n, cpg.N_PARAMS)))
    action, tp = parallel.shard_envs((action, tp))
    xy, mud, bad = _rollout_fn(cfg, n_steps)(action, tp)
    xy, mud, bad = np.asarray(xy)[:n], np.asarray(mud)[:n], np.asarray(bad)[:n]
    dt = cfg.n_substeps * cfg.sim.sim_dt
    return {
        "time": np.arange(n_steps + 1) * dt,
        "xy": xy,
        "terrain": mud.astype(np.int32),
        "progress": xy[:, -1, 1] - xy[:, 0, 1],
        "bad_state": bad.sum(axis=1),
    }
