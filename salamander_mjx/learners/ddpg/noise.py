"""Ornstein-Uhlenbeck exploration noise, eq. (12): dx = beta (mu - x) dt + sigma dW, per env and
per action dimension (Sect. 3.4: only the drive, mu 0.3, beta 0.5, sigma 0.1)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def ou_step(x: jax.Array, key: jax.Array, mu, beta, sigma, dt: float) -> jax.Array:
    """One Euler-Maruyama step of eq. (12). x: [n_envs, n_dims]; mu, beta, sigma: [n_dims]."""
    dw = jax.random.normal(key, x.shape, x.dtype) * jnp.sqrt(dt)
    return x + beta * (mu - x) * dt + sigma * dw
