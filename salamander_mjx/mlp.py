"""Plain MLPs as parameter pytrees (a list of {"w": [in, out], "b": [out]} per layer), and the
squashed MLP policy that maps a state onto normalized CPG actions. Shared by every learner and by
`policy.actor`: no learner owns it (DDPG's 500-300 architecture is `learners.ddpg.networks`).
The output heads: tanh for some outputs (the env's `ActionSpec.tanh_heads`: its angle scalings)
and sigmoid for the rest; a sigmoid head s in (0, 1) is mapped onto the normalized action by
2 s - 1.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def mlp_init(key: jax.Array, sizes, final_scale: float = 3e-3) -> list:
    """Fan-in uniform init (DDPG paper); the last layer U(-final_scale, final_scale)."""
    params = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        kw, kb = jax.random.split(k)
        lim = final_scale if i == len(sizes) - 2 else 1.0 / np.sqrt(n_in)
        params.append(
            {
                "w": jax.random.uniform(kw, (n_in, n_out), jnp.float32, -lim, lim),
                "b": jax.random.uniform(kb, (n_out,), jnp.float32, -lim, lim),
            }
        )
    return params


def mlp_apply(params: list, x: jax.Array) -> jax.Array:
    """ReLU hidden layers, linear output."""
    for layer in params[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


def squashed_apply(params: list, obs: jax.Array, tanh_heads) -> jax.Array:
    """Deterministic policy mu(s): [.., obs] -> [.., act] in (-1, 1); tanh_heads [act] bool
    (static) selects tanh output heads, the others are sigmoid heads mapped by 2 s - 1. obs must
    have the actor's input size (ValueError otherwise: no silent prefix)."""
    n_in = params[0]["w"].shape[-2]
    if obs.shape[-1] != n_in:
        raise ValueError(f"actor_apply: observation of size {obs.shape[-1]}; the actor takes {n_in}")
    z = mlp_apply(params, obs)
    heads = jnp.asarray(np.asarray(tanh_heads, bool))
    return jnp.where(heads, jnp.tanh(z), 2.0 * jax.nn.sigmoid(z) - 1.0)
