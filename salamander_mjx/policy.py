"""What drives the CPG in a rollout: one `Policy` type for fixed gaits, terrain switches and actors.

    policy.load("paper_ground")          Table 1 ground column, every step
    policy.load("paper_switch")          ground column on ground, mud column in mud (`by_terrain`)
    policy.load("best_switch")           ground column on ground, drive BEST_SWITCH_MUD_DRIVE in mud
    policy.load("runs/my-run")           a training run's latest actor (also a checkpoint .npz)
    policy.fixed(params)                 any physical CPG parameter vector [26]
    policy.by_terrain(ground, mud)       two of them, switched on the observed terrain kind
                                         (`more=` gaits for the env's later kinds)
    policy.actor(weights)                actor MLP weights (list of {"w", "b"}, `mlp.squashed_apply`)
    policy.function(apply, params)       any other network: action = apply(params, obs) (Brax agents)
    policy.act(p, obs)                   action [.., 26] in [-1, 1], inside jitted code

A `Policy` is a pytree: its `kind` and `name` are static, its parameters are ordinary arrays, so
new weights reuse compiled code and a policy is passed to jitted functions as an argument. A
tuple of policies drives equal blocks of a batch (`act`), which is how evaluation runs several
policies on paired starts in one rollout. Everything is validated before anything compiles.
"""

from __future__ import annotations

import pathlib
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from salamander_mjx import cpg, env as env_lib
from salamander_mjx import mlp

NAMED = ("paper_ground", "paper_mud", "paper_switch", "best_switch")

BEST_SWITCH_MUD_DRIVE = 2.0
"""Drive of the best fixed terrain switch found on the mud course v2 (the other 25 parameters
Table 1's ground column): reached the target in 0.94 of 256 paired starts, against 0.88 for the
Table 1 switch and 0.22 for drive 2.5 (`python -m experiments.mud_gait_search --drives 2.0,2.5
--repeats 256`, docs/terrain.md). Evaluation reports it as the oracle a terrain-switching policy
can be measured against."""


@struct.dataclass
class Policy:
    """params: "fixed": action [26] (or [N, 26], one gait per env of a batch of N);
    "by_terrain": actions [K, 26], one row per terrain kind in the observation's slot order
    (ground, mud, ...; or [K, N, 26] per env); on a kind past its K rows it acts with row 0, the
    ground gait (a switch on mud, like Table 1's, needs no row for an edge kind); "actor": the
    actor MLP's layers; "function": whatever `apply` takes.
    name: a label for tables and plots.
    apply: "function" only: (params, obs [N, 7]) -> action [N, 26] in [-1, 1], jittable; static
      (part of the compiled code's identity: reuse one function object for policies of one network,
      e.g. `brax_agents.policy`, so they share a compiled rollout)."""

    params: Any
    kind: str = struct.field(pytree_node=False)
    name: str = struct.field(pytree_node=False, default="")
    apply: Any = struct.field(pytree_node=False, default=None)


def _check_gait(params) -> np.ndarray:
    p = np.asarray(params, dtype=np.float64)
    if p.shape != (cpg.N_PARAMS,):
        raise ValueError(f"policy: a fixed gait needs {cpg.N_PARAMS} CPG parameters, got shape {p.shape}")
    for i, (v, lo, hi) in enumerate(zip(p, cpg.PARAM_LOW, cpg.PARAM_HIGH)):
        if not np.isfinite(v) or v < lo - 1e-6 or v > hi + 1e-6:
            raise ValueError(f"policy: {cpg.PARAM_NAMES[i]}={float(v)!r}: allowed [{lo:g}, {hi:g}] (finite)")
    return p.astype(np.float32)


def fixed(params, name: str = "fixed") -> Policy:
    """A fixed gait from physical CPG parameters [26]; raises ValueError naming a bad entry."""
    return Policy(jnp.asarray(cpg.to_action(_check_gait(params)), jnp.float32), "fixed", name)


def by_terrain(ground_params, mud_params, name: str = "by_terrain", more=()) -> Policy:
    """A non-learned terrain switch: one fixed gait on ground, another in mud (physical [26]
    each), e.g. Table 1's two columns; `more`: gaits for the env's later terrain kinds, in slot
    order (`task.terrain_kinds`; kinds without one take the ground gait)."""
    rows = [fixed(p).params for p in (ground_params, mud_params, *more)]
    if len(rows) > env_lib.C.TERRAIN_SLOTS:
        raise ValueError(
            f"policy: by_terrain got {len(rows)} gaits; allowed: at most {env_lib.C.TERRAIN_SLOTS}, "
            "one per terrain slot of the observation"
        )
    return Policy(jnp.stack(rows), "by_terrain", name)


def actor(weights, name: str = "policy") -> Policy:
    """A trained actor: `weights` is a list of {"w": [in, out], "b": [out]} layers."""
    if not (isinstance(weights, (list, tuple)) and weights and all(isinstance(x, dict) for x in weights)):
        raise ValueError("policy: actor weights must be a non-empty list of {'w', 'b'} layers")
    return Policy([{"w": jnp.asarray(x["w"]), "b": jnp.asarray(x["b"])} for x in weights], "actor", name)


def function(apply, params, name: str = "function") -> Policy:
    """A policy computed by `apply(params, obs)` (a network this package does not define, e.g. one
    of Brax's agents: `brax_agents.policy`); `apply` must return actions in [-1, 1]."""
    if not callable(apply):
        raise ValueError(f"policy: apply must be callable, got {type(apply).__name__}")
    return Policy(params, "function", name, apply)


def with_drive(params, drive: float) -> np.ndarray:
    """A copy of physical CPG parameters [26] with the drive set to `drive` (validated)."""
    p = np.array(params, np.float32)
    p[env_lib.ACTION_SPEC.exploration] = drive
    return _check_gait(p)


def load(spec) -> Policy:
    """Any accepted description (module docstring) as a `Policy`; raises ValueError if unknown."""
    if isinstance(spec, Policy):
        return spec
    if isinstance(spec, str) and spec.lower() in NAMED:
        name = spec.lower()
        if name == "paper_switch":
            return by_terrain(cpg.PAPER_GROUND, cpg.PAPER_MUD, "PAPER_GROUND->PAPER_MUD")
        if name == "best_switch":
            mud = with_drive(cpg.PAPER_GROUND, BEST_SWITCH_MUD_DRIVE)
            return by_terrain(cpg.PAPER_GROUND, mud, f"PAPER_GROUND->drive {BEST_SWITCH_MUD_DRIVE:g}")
        return fixed(cpg.PAPER_GROUND if name == "paper_ground" else cpg.PAPER_MUD, name.upper())
    if isinstance(spec, (str, pathlib.Path)):
        from salamander_mjx import rundir  # a run directory or checkpoint file

        p = pathlib.Path(spec)
        if not (p.is_dir() or (p.suffix == ".npz" and p.is_file())):
            raise ValueError(
                f"policy: {str(spec)!r} is neither a run directory nor a checkpoint .npz, "
                f"nor one of {', '.join(NAMED)}"
            )
        return actor(rundir.load_actor(p), f"policy:{p.name}")
    if isinstance(spec, (list, tuple)) and spec and isinstance(spec[0], dict):
        return actor(spec)
    return fixed(spec)


def act(policies: Policy | Sequence[Policy], obs: jax.Array) -> jax.Array:
    """Action [N, 26] in [-1, 1] for observations [N, 7] (jittable). With a tuple of k policies,
    policy i acts on rows [i N/k, (i+1) N/k) (N must split evenly)."""
    if isinstance(policies, Policy):
        return _act_one(policies, obs)
    k = len(policies)
    if obs.shape[0] % k:
        raise ValueError(f"policy.act: {obs.shape[0]} observations do not split into {k} equal blocks")
    n = obs.shape[0] // k
    return jnp.concatenate([_act_one(p, obs[i * n : (i + 1) * n]) for i, p in enumerate(policies)])


def _act_one(p: Policy, obs: jax.Array) -> jax.Array:
    if p.kind == "fixed":
        return jnp.broadcast_to(p.params, obs.shape[:-1] + (cpg.N_PARAMS,))
    if p.kind == "by_terrain":
        out = p.params[0]
        for slot in range(1, p.params.shape[0]):
            out = jnp.where(env_lib.on_terrain(obs, slot)[..., None], p.params[slot], out)
        return jnp.broadcast_to(out, obs.shape[:-1] + (cpg.N_PARAMS,))
    if p.kind == "actor":
        return mlp.squashed_apply(p.params, obs, env_lib.ACTION_SPEC.tanh_heads)
    if p.kind == "function":
        return p.apply(p.params, obs)
    raise ValueError(f"policy: kind={p.kind!r}: allowed: fixed, by_terrain, actor, function")
