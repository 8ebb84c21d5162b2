"""Bias-corrected Adam (Kingma & Ba 2015) and soft target updates, over any parameter pytree."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class AdamState(NamedTuple):
    count: jax.Array  # int32 [] steps taken
    mu: object  # first-moment pytree (like params)
    nu: object  # second-moment pytree


def adam_init(params) -> AdamState:
    z = jax.tree.map(jnp.zeros_like, params)
    return AdamState(jnp.zeros((), jnp.int32), z, jax.tree.map(jnp.zeros_like, params))


def adam_update(grads, state: AdamState, params, lr, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8):
    """One Adam step: returns (new params, new state). Descends along `grads`."""
    count = state.count + 1
    mu = jax.tree.map(lambda m, g: b1 * m + (1 - b1) * g, state.mu, grads)
    nu = jax.tree.map(lambda v, g: b2 * v + (1 - b2) * g * g, state.nu, grads)
    t = count.astype(jnp.float32)
    c1, c2 = 1 - b1**t, 1 - b2**t
    new = jax.tree.map(lambda p, m, v: p - lr * (m / c1) / (jnp.sqrt(v / c2) + eps), params, mu, nu)
    return new, AdamState(count, mu, nu)


def soft_update(target, online, tau):
    """target <- tau * online + (1 - tau) * target (Sect. 3.2)."""
    return jax.tree.map(lambda t, o: tau * o + (1 - tau) * t, target, online)
