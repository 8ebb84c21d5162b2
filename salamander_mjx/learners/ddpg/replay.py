"""Fixed-capacity replay buffer as device arrays: a ring buffer taking a whole env batch per step."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Transition(NamedTuple):
    """One transition per env; leading axis [n] when batched."""

    obs: jax.Array  # [.., obs]
    action: jax.Array  # [.., act] normalized
    reward: jax.Array  # [..]
    next_obs: jax.Array  # [.., obs] the true next observation (before any auto-reset)
    terminated: jax.Array  # [..] 1 if the episode ended by termination (no bootstrap)


class ReplayState(NamedTuple):
    data: Transition  # each leaf [capacity, ...]
    insert_pos: jax.Array  # int32 [] next slot to write
    size: jax.Array  # int32 [] filled slots (<= capacity)


def replay_init(capacity: int, obs_size: int, action_size: int) -> ReplayState:
    if capacity < 1:
        raise ValueError(f"replay capacity={capacity}: must be >= 1")
    z = lambda *s: jnp.zeros((capacity, *s), jnp.float32)  # noqa: E731
    return ReplayState(
        Transition(z(obs_size), z(action_size), z(), z(obs_size), z()),
        jnp.zeros((), jnp.int32),
        jnp.zeros((), jnp.int32),
    )


def finite_mask(batch: Transition) -> jax.Array:
    """[n] True where every field of the transition is finite."""
    ok = [jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)), axis=1) for x in batch]
    return jnp.all(jnp.stack(ok), axis=0)


def replay_add(state: ReplayState, batch: Transition, valid: jax.Array | None = None) -> ReplayState:
    """Insert the finite (and `valid` [n], if given) transitions of a batch [n], wrapping around.

    The valid rows are compacted to the front (stable order), so the buffer only ever holds
    finite data; n must not exceed the capacity.
    """
    capacity = state.data.reward.shape[0]
    n = batch.reward.shape[0]
    if n > capacity:
        raise ValueError(f"replay_add: batch of {n} transitions exceeds capacity {capacity}")
    ok = finite_mask(batch)
    if valid is not None:
        ok = ok & valid
    order = jnp.argsort(~ok, stable=True)  # valid rows first
    k = jnp.sum(ok).astype(jnp.int32)
    rows = jax.tree.map(lambda x: x[order], batch)
    slot = (state.insert_pos + jnp.arange(n)) % capacity
    write = jnp.arange(n) < k
    # Rows beyond k are written to a slot and then restored: keep the old contents there.
    data = jax.tree.map(
        lambda buf, x: buf.at[slot].set(jnp.where(write.reshape((-1,) + (1,) * (x.ndim - 1)), x, buf[slot])),
        state.data,
        rows,
    )
    return ReplayState(data, (state.insert_pos + k) % capacity, jnp.minimum(state.size + k, capacity))


def replay_sample(state: ReplayState, key: jax.Array, batch_size: int) -> Transition:
    """Uniform sample of `batch_size` filled slots (with replacement)."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree.map(lambda x: x[idx], state.data)
