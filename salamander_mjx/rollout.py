"""The one rollout engine: a batch of salamanders driven by policies for a fixed number of control
steps, in one jitted `lax.scan`, with pluggable recorders and reducers.

    out = rollout.run(env, policy, n_steps, keys=keys, terrain=tp, record=fn, reduce=(init, update))

Every user of rollouts is a recorder or a reducer over the same scan: `open_loop` below (girdle
paths), `analysis.trace` (everything, one env), `sweeps.sweep` (per-env statistics, reduced in the
scan so memory does not grow with the steps) and `evaluation.evaluate` (whole episodes, outcomes).
Its one differentiable variant, `final_state`, is the rollout that `jax.grad` goes through
(`gradients.mud_progress`, `adaptation.objective`): one env, no recorders, each step optionally
rematerialised in the backward pass.

Episodes are not auto-reset here: an env that finishes keeps stepping (its terrain and CPG go on),
and `Step.alive` says whether its first episode was still running before the step, so recorders
mask what comes after an end. The batch is padded to split evenly over the devices (one CPU
device per core) and sharded; results come back unpadded as numpy arrays.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State

from salamander_mjx import cpg, parallel, terrain
from salamander_mjx import env as env_lib
from salamander_mjx import policy as policy_lib
from salamander_mjx.config import Config
from salamander_mjx.env import SalamanderEnv
from salamander_mjx.policy import Policy


class Step(NamedTuple):
    """What a recorder or reducer sees of one control step (every leaf batched [N, ...])."""

    t: jax.Array  # int32 [] index of the step (0-based); it ends at time (t + 1) * env.dt
    state: State  # before the step
    action: jax.Array  # [N, 26] normalized action taken
    next: State  # after the step (a bad state already reset in place by the env)
    alive: jax.Array  # [N] bool: the env's first episode had not ended before this step


class Result(NamedTuple):
    """numpy pytrees, unpadded: initial (the `initial` function of the first state), records
    (`record` of every step, [T, N, ...]) and summary (the reducer's final accumulator)."""

    initial: Any
    records: Any
    summary: Any


@functools.lru_cache(maxsize=8)
def env_for(cfg: Config) -> SalamanderEnv:
    """One env (and MJX model) per config, shared by the library's rollouts."""
    return SalamanderEnv(cfg)


def scan(env: SalamanderEnv, policies, s0: State, n_steps: int, record=None, reduce=None, initial=None):
    """The jittable core: `n_steps` batched env steps from `s0` [N] under `policies` (a `Policy`
    or a tuple of them acting on equal blocks, `policy.act`). record(Step) -> pytree per step;
    reduce = (init(s0) -> acc, update(acc, Step) -> acc); initial(s0) -> pytree. Returns
    (initial(s0), stacked records, final acc), None where a function is not given."""
    init_fn, update_fn = reduce if reduce is not None else (None, None)
    acc0 = init_fn(s0) if init_fn is not None else None
    alive0 = jnp.ones(s0.done.shape, bool)

    def body(carry, t):
        s, alive, acc = carry
        a = policy_lib.act(policies, s.obs)
        nxt = env.step_batch(s, a)
        step = Step(t, s, a, nxt, alive)
        acc = update_fn(acc, step) if update_fn is not None else None
        out = record(step) if record is not None else None
        return (nxt, alive & ~(nxt.done > 0), acc), out

    (_, _, acc), records = jax.lax.scan(body, (s0, alive0, acc0), jnp.arange(n_steps, dtype=jnp.int32))
    return (initial(s0) if initial is not None else None), records, acc


def final_state(env: SalamanderEnv, act: Callable, s0: State, n_steps: int, remat: bool = False) -> State:
    """The differentiable rollout: `n_steps` control steps of one env (unbatched: vmap it over
    starts) from `s0`, the action act(obs [obs_size]) -> normalized action [26] at each step;
    returns the final state. No alive mask and no records (an objective reads the final state; an
    episode's end does not stop the physics, as in `scan`). remat: each control step is
    recomputed in the backward pass (`jax.checkpoint`), so the backward pass's memory grows with
    the control steps, not the substeps. Differentiable in the physics only in the differentiable
    mode (`gradients.require_differentiable`)."""

    def body(s, _):
        return env.step(s, act(s.obs)), None

    s, _ = jax.lax.scan(jax.checkpoint(body) if remat else body, s0, None, length=n_steps)
    return s


@functools.lru_cache(maxsize=64)
def _compiled(env: SalamanderEnv, n_steps: int, record, reduce, initial):
    def run_(policies, keys, tp):
        s0 = jax.vmap(env.reset)(keys, tp)
        return scan(env, policies, s0, n_steps, record, reduce, initial)

    return jax.jit(run_)


def run(
    env: SalamanderEnv,
    policies: Policy | Sequence[Policy],
    n_steps: int,
    *,
    keys=None,
    terrain_params=None,
    n_envs: int | None = None,
    record: Callable | None = None,
    reduce=None,
    initial: Callable | None = None,
) -> Result:
    """Roll out `policies` from the start line for `n_steps` control steps, all envs in one call.

    Args:
      env: the env (its config sets timing, task and default terrain).
      policies: a `Policy`, or a tuple of k policies: then every per-env input describes one
        block of n envs and is repeated for each policy (paired starts), N = k n.
      n_steps: control steps (static).
      keys: reset keys [n] (default: PRNGKey(0) for every env).
      terrain_params: `TerrainParams` batched [n] (default: the config's terrain).
      n_envs: n when neither keys nor terrain_params give it (default 1).
      record, reduce, initial: see `scan`; module-level functions (they key the compile cache).
    Returns:
      `Result` of numpy arrays, batch axes unpadded (k n envs, block by block).
    """
    if isinstance(policies, (tuple, list)):
        policies = tuple(policies)
    blocks = len(policies) if isinstance(policies, tuple) else 1
    sizes = {x.shape[0] for x in (keys, *jax.tree.leaves(terrain_params)) if x is not None}
    if len(sizes) > 1:
        raise ValueError(f"rollout: keys and terrain_params disagree on the number of envs: {sorted(sizes)}")
    n = sizes.pop() if sizes else (n_envs or 1)
    if keys is None:
        keys = jnp.broadcast_to(jax.random.PRNGKey(0), (n, 2))
    if terrain_params is None:
        terrain_params = env.terrain_default.batched(n)
    sharded = env.backend != "c"  # the C backend's batch runs on one device (`parallel.env_devices`)
    size = parallel.padded_size(n, blocks, None if sharded else 1)
    keys, tp = parallel.pad_envs((keys, terrain_params), size)
    if blocks > 1:  # every block the same starts and terrains
        keys, tp = jax.tree.map(lambda x: jnp.concatenate([x] * blocks), (keys, tp))
    if sharded:
        keys, tp = parallel.shard_envs((keys, tp))
    if sharded and jax.device_count() > 1:  # the weights on every device
        policies = parallel.replicated(policies)
    # Names label tables and plots, not programs: without them, policies of one kind and shape
    # (e.g. PAPER_GROUND and PAPER_MUD, or two trained actors) share one compiled rollout.
    if isinstance(policies, tuple):
        policies = tuple(p.replace(name="") for p in policies)
    else:
        policies = policies.replace(name="")
    initial_out, records, summary = _compiled(env, int(n_steps), record, reduce, initial)(policies, keys, tp)
    keep = np.concatenate([np.arange(n) + b * size for b in range(blocks)])

    def unpad(x, axis):
        x = parallel.to_host(x)
        return x if x.shape[axis] == len(keep) else np.take(x, keep, axis=axis)

    return Result(
        jax.tree.map(lambda x: unpad(x, 0), initial_out),
        jax.tree.map(lambda x: unpad(x, 1), records),
        jax.tree.map(lambda x: unpad(x, 0), summary),
    )


def n_steps_for(env: SalamanderEnv, duration_s: float) -> int:
    """Whole control steps in `duration_s` (at least one)."""
    return max(1, int(round(duration_s / env.dt)))


# ----- open-loop runs: girdle paths of fixed gaits ------------------------------------------
def _path_initial(s0: State):
    return env_lib.girdle_xy(s0.obs), env_lib.in_mud(s0.obs)


def _path_record(step: Step):
    nxt = step.next
    return (
        env_lib.girdle_xy(nxt.obs),
        env_lib.in_mud(nxt.obs),
        nxt.info["bad_state"],
        nxt.metrics["uprightness"],
    )


def open_loop(cfg: Config, params, duration_s: float, mud_friction=None, keys=None, **terrain_values):
    """Run fixed CPG gaits from the start line, one env per terrain value, in one batched call.

    Args:
      cfg: configuration (terrain defaults, timing).
      params: physical CPG parameters [26] (one gait for all envs) or [N, 26].
      duration_s: rollout length [s] (rounded to whole control steps).
      mud_friction: None (config value, one env) or an array [N]: one env each.
      keys: reset keys [N, 2] (random starts as drawn by `cfg.task`'s reset noise); default: one
        key, PRNGKey(0), for every env.
      **terrain_values: other terrain parameters as arrays [N] or scalars (names of TerrainConfig).
    Returns:
      dict of numpy arrays: time [T], xy [N, T, 2] girdle midpoint, terrain [N, T] (0 ground,
      1 mud), progress [N] metres gained toward the target (+y), bad_state [N] count of resets,
      upside_down [N] bool (a girdle's up vector pointed down at some control step).
    """
    if mud_friction is not None:
        terrain_values["mud_friction"] = mud_friction
    sizes = {np.size(v) for v in terrain_values.values() if np.ndim(v) > 0}
    params = np.asarray(params, np.float32)
    if params.shape[-1:] != (cpg.N_PARAMS,) or params.ndim > 2:
        raise ValueError(f"open_loop: params has shape {params.shape}, expected [26] or [N, 26]")
    if params.ndim == 2:
        sizes.add(params.shape[0])
    if keys is not None:
        keys = jnp.asarray(keys)
        if keys.ndim != 2:
            raise ValueError(f"open_loop: keys has shape {keys.shape}, expected [N, 2]")
        sizes.add(keys.shape[0])
    if len(sizes) > 1:
        raise ValueError(f"open_loop: batched inputs disagree on the number of envs: {sorted(sizes)}")
    n = sizes.pop() if sizes else 1
    env = env_for(cfg)
    tp = terrain.TerrainParams.from_config(cfg.terrain).batched(n, **terrain_values)
    # One fixed gait per env: a "fixed" policy whose action is batched like the envs (padded alike).
    actions = jnp.broadcast_to(cpg.to_action(params), (n, cpg.N_PARAMS))
    one = env.backend == "c"  # one device (`parallel.env_devices`), so no padding
    actions = parallel.pad_envs(actions, parallel.padded_size(n, 1, 1 if one else None))
    n_steps = n_steps_for(env, duration_s)
    res = run(
        env,
        Policy(actions, "fixed", "open_loop"),
        n_steps,
        keys=keys,
        terrain_params=tp,
        record=_path_record,
        initial=_path_initial,
    )
    (xy0, mud0), (xy, mud, bad, up) = res.initial, res.records
    xy = np.concatenate([xy0[None], xy]).swapaxes(0, 1)
    mud = np.concatenate([mud0[None], mud]).swapaxes(0, 1)
    return {
        "time": np.arange(n_steps + 1) * env.dt,
        "xy": xy,
        "terrain": mud.astype(np.int32),
        "progress": xy[:, -1, 1] - xy[:, 0, 1],
        "bad_state": bad.sum(axis=0),
        "upside_down": (up < 0).any(axis=0),
    }
