"""Gradients of progress through the MJX rollout, and their check against finite differences.

    f = mud_progress(cfg, horizon_s, mud_start=-10.0)   # f(params [26], terrain overrides, key) -> [m]
    jax.grad(f)(cpg.PAPER_GROUND, {"mud_friction": 0.3}, jax.random.PRNGKey(0))
    check(cfg, horizons_s=(0.1, 1.0), ...)               # analytic vs central differences, per start

The rollout is the env's own step (CPG ODE, servos, contact, mud) under fixed CPG parameters,
from the start line of one reset key. Differentiable mode needs `sim.iterations=1` (MJX's solver
loop is not reverse-differentiable otherwise) and `sim.cone=pyramidal`; `require_differentiable`
says so in one line for any other config.
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import cpg, rollout, terrain
from salamander_mjx import env as env_lib
from salamander_mjx.config import Config


def require_differentiable(cfg: Config) -> None:
    """Raise ValueError unless cfg is in the differentiable mode (`config.DIFFERENTIABLE`: MJX,
    sim.iterations=1, pyramidal)."""
    if cfg.sim.backend != "mjx":
        raise ValueError(
            f"gradients: sim.backend={cfg.sim.backend!r}; jax.grad goes through the MJX backend only: "
            "sim.backend=mjx (config.DIFFERENTIABLE sets it)"
        )
    if cfg.sim.iterations != 1 or cfg.sim.cone != "pyramidal":
        raise ValueError(
            f"gradients: sim.iterations={cfg.sim.iterations}, sim.cone={cfg.sim.cone!r}; jax.grad through "
            "MJX needs sim.iterations=1 and sim.cone=pyramidal"
        )


def mud_progress(cfg: Config, horizon_s: float, strict: bool = True, **terrain_values) -> Callable:
    """A differentiable function progress(params, terrain_overrides, key) -> girdle progress [m]
    along +y over `horizon_s` from the start line drawn with reset key `key` [2].

    params: physical CPG parameters [26]; terrain_overrides: dict of TerrainParams fields (scalars,
    differentiable), e.g. {"mud_friction": 0.3}, or None. **terrain_values: fixed terrain changes
    (e.g. mud_start=-10.0 for mud from the start). Not jitted; wrap it in jax.jit / jax.grad /
    jax.vmap (over keys: one compile for every start). strict=False skips the differentiable-mode
    check (to measure what other solver settings give)."""
    if strict:
        require_differentiable(cfg)
    env = env_lib.SalamanderEnv(cfg)
    n_steps = max(1, int(round(horizon_s / env.dt)))
    base = terrain.TerrainParams.from_config(cfg.terrain)
    base = base.replace(**{k: jnp.float32(v) for k, v in terrain_values.items()})

    def progress(params, terrain_overrides, key):
        tp = base.replace(**(terrain_overrides or {}))
        s0 = env.reset(key, tp)
        a = cpg.to_action(params)
        s = rollout.final_state(env, lambda obs: a, s0, n_steps)
        return env_lib.girdle_y(s.obs) - env_lib.girdle_y(s0.obs)

    return progress


def check(
    cfg: Config,
    horizons_s: Sequence[float],
    n_starts: int = 4,
    params=None,
    param_names: Sequence[str] = ("drive", "limb_cv1"),
    param_eps: float = 0.02,
    terrain_eps: dict | None = None,
    strict: bool = True,
    **terrain_values,
) -> list[dict]:
    """Analytic gradient vs central finite differences, per horizon and random start.

    Args:
      cfg: a differentiable config; its task's reset noise draws the starts (key i of PRNGKey(1)).
      horizons_s: rollout lengths [s]; n_starts: starts per horizon (vmapped: one compile each).
      params: physical CPG parameters [26] (default PAPER_GROUND); param_names: parameters checked,
        each with step param_eps (physical units).
      terrain_eps: {terrain field: FD step} checked too (default mud_friction 0.01, mud_drag_foot 200).
      strict: as in `mud_progress`.
      **terrain_values: fixed terrain changes (e.g. mud_start=-10.0).
    Returns one dict per (horizon, variable, start; start -1: the mean over starts): horizon_s, start,
    variable, grad, fd, fd_half (the central difference at half the step: where fd and fd_half
    disagree the function is not smooth at that scale), rel_err = |grad - fd| / |fd| (inf where fd
    is 0 and grad is not).
    """
    params = jnp.asarray(cpg.PAPER_GROUND if params is None else params, jnp.float32)
    terrain_eps = {"mud_friction": 0.01, "mud_drag_foot": 200.0} if terrain_eps is None else terrain_eps
    tp0 = terrain.TerrainParams.from_config(cfg.terrain).replace(
        **{k: jnp.float32(v) for k, v in terrain_values.items()}
    )
    t0 = {k: jnp.float32(getattr(tp0, k)) for k in terrain_eps}
    keys = jax.random.split(jax.random.PRNGKey(1), n_starts)
    rows = []
    for h in horizons_s:
        f = mud_progress(cfg, h, strict, **terrain_values)
        fj = jax.jit(jax.vmap(f, in_axes=(None, None, 0)))
        gj = jax.jit(jax.vmap(jax.grad(f, argnums=(0, 1)), in_axes=(None, None, 0)))
        gp, gt = gj(params, t0, keys)  # [n, 26], {name: [n]}
        cases = []
        for name in param_names:
            j = cpg.PARAM_NAMES.index(name)
            cases.append((name, np.asarray(gp[:, j]), lambda e, j=j: (params.at[j].add(e), t0), param_eps))
        for name, eps in terrain_eps.items():
            cases.append(
                (name, np.asarray(gt[name]), lambda e, name=name: (params, {**t0, name: t0[name] + e}), eps)
            )
        for name, g, shift, eps in cases:

            def diff(e):
                return (np.asarray(fj(*shift(e), keys)) - np.asarray(fj(*shift(-e), keys))) / (2 * e)

            fd, fd_half = diff(eps), diff(eps / 2)
            for i, (gi, fi, hi) in enumerate(
                zip([*g, g.mean()], [*fd, fd.mean()], [*fd_half, fd_half.mean()])
            ):
                err = abs(gi - fi) / abs(fi) if fi != 0 else (0.0 if gi == 0 else np.inf)
                rows.append(
                    {
                        "horizon_s": float(h),
                        "start": i if i < n_starts else -1,
                        "variable": name,
                        "grad": float(gi),
                        "fd": float(fi),
                        "fd_half": float(hi),
                        "rel_err": float(err),
                    }
                )
    return rows
