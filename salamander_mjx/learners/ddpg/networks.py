"""Actor and critic MLPs (Sect. 3.2): two hidden ReLU layers of 500 and 300 units.

Parameters are plain pytrees: a list of {"w": [in, out], "b": [out]} per layer.
Actor: state [.., obs] -> action [.., act] in (-1, 1). The paper uses tanh output heads for some
outputs (the env's `ActionSpec.tanh_heads`: its angle scalings) and sigmoid heads for the rest;
a sigmoid head s in (0, 1) is mapped onto the normalized action by 2 s - 1.
Critic: (state [.., obs], action [.., act]) -> Q [..], linear output. Optionally a pair of
critics (clipped double-Q, as in TD3): their parameters stacked on a leading axis of 2.
Nothing here knows the robot: sizes and heads come from the env.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from salamander_mjx.mlp import mlp_apply, mlp_init
from salamander_mjx.mlp import squashed_apply as actor_apply

__all__ = ["HIDDEN", "actor_apply", "actor_init", "critic_apply", "critic_init", "critic_values", "mlp_apply",
           "mlp_init", "num_critics"]

HIDDEN = (500, 300)


def actor_init(key: jax.Array, obs_size: int, action_size: int, hidden=HIDDEN) -> list:
    return mlp_init(key, (obs_size, *hidden, action_size))


def critic_init(key: jax.Array, obs_size: int, action_size: int, hidden=HIDDEN, n_critics: int = 1) -> list:
    """One critic, or `n_critics` independently initialised ones stacked on a leading axis."""
    sizes = (obs_size + action_size, *hidden, 1)
    if n_critics == 1:
        return mlp_init(key, sizes)
    return jax.vmap(lambda k: mlp_init(k, sizes))(jax.random.split(key, n_critics))


def num_critics(params: list) -> int:
    """1 for a single critic, else the size of the stacking axis (static: read from shapes)."""
    return 1 if params[0]["w"].ndim == 2 else params[0]["w"].shape[0]


def critic_values(params: list, obs: jax.Array, action: jax.Array) -> jax.Array:
    """Q of every critic: [n_critics, ..]."""
    one = lambda p: mlp_apply(p, jnp.concatenate([obs, action], axis=-1))[..., 0]  # noqa: E731
    if num_critics(params) == 1:
        return one(params)[None]
    return jax.vmap(one)(params)


def critic_apply(params: list, obs: jax.Array, action: jax.Array) -> jax.Array:
    """Q(s, a): [..] (linear output); for a critic pair, the first one (the one the actor follows)."""
    return critic_values(params, obs, action)[0]
