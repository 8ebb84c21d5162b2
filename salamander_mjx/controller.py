"""What drives the CPG in a rollout: a fixed gait (26 parameters) or a trained DDPG policy.

`as_controller` accepts, and validates before anything is compiled:
  - a physical CPG parameter vector [26] (Table 1 order, within `cpg.PARAM_LOW/HIGH`);
  - the names "paper_ground" / "paper_mud" (the Table 1 columns) and "paper_switch" (ground
    column on ground, mud column in mud: `by_terrain`);
  - a training run directory (its latest checkpoint), a checkpoint `.npz`, or an actor
    parameter pytree (list of {"w", "b"} layers as in `ddpg.networks`);
  - a `Controller` (returned unchanged).
`act(controller, obs)` gives the action [.., 26] in [-1, 1] inside jitted code. The controller's
kind is static; its parameters are ordinary arrays, so new policy weights reuse compiled code.
"""

from __future__ import annotations

import io
import json
import pathlib
import re
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import checkpoint, cpg
from salamander_mjx.ddpg import networks


class Controller(NamedTuple):
    """kind: "fixed" (params: action [26]) or "policy" (params: actor pytree); name for labels."""

    kind: str
    params: object
    name: str


def act(ctrl: Controller, obs: jax.Array) -> jax.Array:
    """Action [.., 26] in [-1, 1] for observations [.., 7] (jittable; `ctrl.kind` is static)."""
    if ctrl.kind == "fixed":
        return jnp.broadcast_to(ctrl.params, obs.shape[:-1] + (cpg.N_PARAMS,))
    if ctrl.kind == "by_terrain":  # params [2, 26]: ground row, mud row; obs[..., 1] is the mud flag
        return jnp.where(obs[..., 1:2] > 0.5, ctrl.params[1], ctrl.params[0])
    return networks.actor_apply(ctrl.params, obs)


def by_terrain(ground_params, mud_params, name: str = "by_terrain") -> Controller:
    """A non-learned terrain switch: one fixed gait on ground, another in mud (physical [26]
    each, validated like `fixed`), e.g. Table 1's two columns."""
    g, m = fixed(ground_params).params, fixed(mud_params).params
    return Controller("by_terrain", jnp.stack([g, m]), name)


def fixed(params, name: str = "fixed") -> Controller:
    """A fixed gait from physical CPG parameters [26]; raises ValueError naming a bad entry."""
    p = np.asarray(params, dtype=np.float64)
    if p.shape != (cpg.N_PARAMS,):
        raise ValueError(f"controller: a fixed gait needs {cpg.N_PARAMS} CPG parameters, got shape {p.shape}")
    for i, (v, lo, hi) in enumerate(zip(p, cpg.PARAM_LOW, cpg.PARAM_HIGH)):
        if not np.isfinite(v) or v < lo - 1e-6 or v > hi + 1e-6:
            raise ValueError(f"controller: {cpg.PARAM_NAMES[i]}={float(v)!r}: allowed [{lo:g}, {hi:g}] (finite)")
    return Controller("fixed", jnp.asarray(cpg.to_action(p.astype(np.float32)), jnp.float32), name)


_ACTOR_LEAF = re.compile(r"^\.ddpg\.actor\[(\d+)\]\['(w|b)'\]$")


def load_actor(path) -> list:
    """The actor weights of a training run: `path` is a run directory (latest checkpoint), its
    `checkpoints/` folder or a checkpoint `.npz`. Verifies the checkpoint's sha256."""
    p = pathlib.Path(path)
    if p.is_dir():
        ck = p / "checkpoints" if (p / "checkpoints").is_dir() else p
        npz = checkpoint.latest(ck)
        if npz is None:
            raise ValueError(f"controller: {p} holds no checkpoint (expected a run directory or checkpoints/ with LATEST)")
    elif p.suffix == ".npz" and p.is_file():
        npz = p
    else:
        raise ValueError(f"controller: {str(path)!r} is neither a run directory nor a checkpoint .npz, "
                         "nor one of paper_ground, paper_mud")
    manifest = json.loads(npz.with_suffix(".json").read_text())
    blob = npz.read_bytes()
    import hashlib

    if hashlib.sha256(blob).hexdigest() != manifest.get("sha256"):
        raise ValueError(f"controller: checkpoint {npz} is corrupt (sha256 differs from its manifest)")
    layers: dict[int, dict] = {}
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        for i, name in enumerate(manifest["names"]):
            m = _ACTOR_LEAF.match(name)
            if m:
                layers.setdefault(int(m.group(1)), {})[m.group(2)] = jnp.asarray(z[f"leaf_{i:05d}"])
    if not layers:
        raise ValueError(f"controller: checkpoint {npz} holds no actor weights (.ddpg.actor[..])")
    return [layers[k] for k in sorted(layers)]


def as_controller(c) -> Controller:
    """Turn any accepted controller description (module docstring) into a `Controller`."""
    if isinstance(c, Controller):
        return c
    if isinstance(c, str) and c.lower() in ("paper_ground", "paper_mud"):
        return fixed(cpg.PAPER_GROUND if c.lower() == "paper_ground" else cpg.PAPER_MUD, c.upper())
    if isinstance(c, str) and c.lower() == "paper_switch":
        return by_terrain(cpg.PAPER_GROUND, cpg.PAPER_MUD, "PAPER_GROUND->PAPER_MUD")
    if isinstance(c, (str, pathlib.Path)):
        return Controller("policy", load_actor(c), f"policy:{pathlib.Path(c).name}")
    if isinstance(c, list) and c and isinstance(c[0], dict):
        return Controller("policy", [{"w": jnp.asarray(layer["w"]), "b": jnp.asarray(layer["b"])} for layer in c], "policy")
    return fixed(c)
