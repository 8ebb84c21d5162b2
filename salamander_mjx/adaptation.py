"""Gradient-based adaptation of the mud gait: Adam on d(progress)/d(CPG parameters) through MJX.

    cfg = load_config("default", [*DIFFERENTIABLE, "adapt.iterations=60"])
    res = adaptation.adapt(cfg, seed=0)                                # settings: cfg.adapt
    gait = res["mud_params"]                                           # physical [26]
    pol = policy.by_terrain(cpg.PAPER_GROUND, gait)                    # evaluated like the policies

The settings are the config's `adapt` section (`config.AdaptConfig`). No learner and no critic:
the objective is the girdle's mean progress over `horizon_s` from
`starts` random starts (fresh starts every iteration: a stochastic gradient averaged over starts,
which is what smooths the chaotic contact rollout, docs/gradients.md), on a course whose mud begins
`mud_start` m ahead of the start line (the fore girdle, whose position sets the terrain, starts
~0.29 m ahead of the girdle midpoint at y = 0), with PAPER_GROUND on firm ground and the candidate gait in mud
(switched on the observed terrain, as `policy.by_terrain`). The candidate is parameterised as
action = tanh(z) (the env's normalized action in [-1, 1]), z starting at PAPER_GROUND's action, and
z follows our own Adam (`optim`). The physics must be in the differentiable mode
(`gradients.require_differentiable`: sim.iterations=1, sim.cone=pyramidal); each control step is
rematerialised in the backward pass (`jax.checkpoint`) so memory grows with the control steps, not
the substeps. A step whose gradient is not finite is skipped and counted.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import cpg, gradients, rollout, terrain
from salamander_mjx import env as env_lib
from salamander_mjx.config import Config
from salamander_mjx import optim


_EDGE = 0.995  # |action| kept inside the tanh's range at the start (a parameter at its bound)


def objective(cfg: Config):
    """f(z [26], keys [K, 2]) -> mean progress [m] over the K starts (jittable, differentiable)."""
    gradients.require_differentiable(cfg)
    acfg = cfg.adapt
    env = env_lib.SalamanderEnv(cfg)
    n_steps = max(1, int(round(acfg.horizon_s / env.dt)))
    tp = terrain.TerrainParams.from_config(cfg.terrain).replace(mud_start=jnp.float32(acfg.mud_start))
    ground = jnp.asarray(cpg.to_action(cpg.PAPER_GROUND), jnp.float32)

    def one(z, key):
        mud = jnp.tanh(z)
        s0 = env.reset(key, tp)
        s = rollout.final_state(
            env, lambda obs: jnp.where(env_lib.in_mud(obs), mud, ground), s0, n_steps, remat=True
        )
        return env_lib.girdle_y(s.obs) - env_lib.girdle_y(s0.obs)

    def f(z, keys):
        return jnp.mean(jax.vmap(one, in_axes=(None, 0))(z, keys))

    return f


def initial_z() -> np.ndarray:
    """z of PAPER_GROUND: arctanh of its normalized action (clipped inside (-1, 1))."""
    a = np.clip(np.asarray(cpg.to_action(cpg.PAPER_GROUND), np.float64), -_EDGE, _EDGE)
    return np.arctanh(a).astype(np.float32)


def adapt(cfg: Config, seed: int = 0, log=print) -> dict:
    """Run the adaptation; returns history (per iteration: progress [m] at the iterate, gradient
    norm, drive, skipped, params_after: the physical gait [26] after the step, wall_s since the
    start, compilation included), mud_params (physical [26], the last iterate), best_params (the iterate
    with the highest progress), wall_s."""
    acfg = cfg.adapt
    f = objective(cfg)
    step = jax.jit(jax.value_and_grad(f))
    z = jnp.asarray(initial_z())
    opt = optim.adam_init(z)
    key = jax.random.PRNGKey(seed)
    hist, best = [], (-np.inf, np.asarray(z))
    drive_i = env_lib.ACTION_SPEC.exploration
    t0 = time.perf_counter()
    for it in range(acfg.iterations):
        key, sub = jax.random.split(key)
        value, g = step(z, jax.random.split(sub, acfg.starts))
        value, gnorm = float(value), float(jnp.linalg.norm(g))
        finite = np.isfinite(value) and np.isfinite(gnorm)
        if finite and value > best[0]:
            best = (value, np.asarray(z))
        if finite:
            g = g * jnp.minimum(1.0, acfg.clip / jnp.maximum(gnorm, 1e-12))
            z, opt = optim.adam_update(-g, opt, z, acfg.lr)  # ascend the progress
        after = np.asarray(cpg.from_action(jnp.tanh(z)), np.float64)
        hist.append(
            {
                "iteration": it,
                "progress_m": value,
                "grad_norm": gnorm,
                "drive": float(after[drive_i]),
                "skipped": not finite,
                "params_after": after,
                "wall_s": time.perf_counter() - t0,
            }
        )
        log(
            f"iteration {it:3d}: progress {value:.4f} m over {acfg.horizon_s:g} s, |grad| {gnorm:.3g}, "
            f"drive {hist[-1]['drive']:.3f}"
        )
    return {
        "history": hist,
        "mud_params": np.asarray(cpg.from_action(jnp.tanh(z)), np.float64),
        "best_params": np.asarray(cpg.from_action(jnp.tanh(jnp.asarray(best[1]))), np.float64),
        "best_progress_m": float(best[0]),
        "skipped": int(sum(h["skipped"] for h in hist)),
        "wall_s": time.perf_counter() - t0,
    }
