"""Actor and critic MLPs (Sect. 3.2): two hidden ReLU layers of 500 and 300 units.

Parameters are plain pytrees: a list of {"w": [in, out], "b": [out]} per layer.
Actor: state [.., 7] -> action [.., 26] in [-1, 1]. The paper uses tanh output heads for the
angle-scaling parameters (the eps_k) and sigmoid heads for the rest; a sigmoid head s in (0, 1)
is mapped onto the env's normalized action by 2 s - 1, so both kinds land in (-1, 1).
Critic: (state [.., 7], action [.., 26]) -> Q [..], linear output; with privileged critic
features (asymmetric actor-critic) its state is [.., 7 + 7] and the actor reads the first 7.
Optionally a pair of critics (clipped double-Q, as in TD3): their parameters stacked on a leading
axis of 2.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import cpg

HIDDEN = (500, 300)
TANH_HEADS = np.array([n.startswith("eps_") for n in cpg.PARAM_NAMES])
"""Which of the 26 outputs use tanh heads (angle scaling); the others use sigmoid heads."""


def mlp_init(key: jax.Array, sizes, final_scale: float = 3e-3) -> list:
    """Fan-in uniform init (DDPG paper); the last layer U(-final_scale, final_scale)."""
    params = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        kw, kb = jax.random.split(k)
        lim = final_scale if i == len(sizes) - 2 else 1.0 / np.sqrt(n_in)
        params.append({"w": jax.random.uniform(kw, (n_in, n_out), jnp.float32, -lim, lim),
                       "b": jax.random.uniform(kb, (n_out,), jnp.float32, -lim, lim)})
    return params


def mlp_apply(params: list, x: jax.Array) -> jax.Array:
    """ReLU hidden layers, linear output."""
    for layer in params[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


def actor_init(key: jax.Array, obs_size: int = 7, action_size: int = 26, hidden=HIDDEN) -> list:
    return mlp_init(key, (obs_size, *hidden, action_size))


def actor_apply(params: list, obs: jax.Array) -> jax.Array:
    """Deterministic policy mu(s): [.., obs] -> [.., 26] in (-1, 1). The actor reads the first
    `in` features of obs, `in` its input size (7): a replayed state with privileged critic
    features appended (ddpg.critic_state=privileged) gives the actor the same 7-d state."""
    z = mlp_apply(params, obs[..., : params[0]["w"].shape[-2]])
    heads = jnp.asarray(TANH_HEADS[: z.shape[-1]])
    return jnp.where(heads, jnp.tanh(z), 2.0 * jax.nn.sigmoid(z) - 1.0)


def critic_init(key: jax.Array, obs_size: int = 7, action_size: int = 26, hidden=HIDDEN, n_critics: int = 1) -> list:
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
