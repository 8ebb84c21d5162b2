"""n-step transitions: a sliding window of each env's last n steps, folded into one transition.

With 1 s control steps a gait change pays off over several steps, through the CPG state the
7-d observation does not show; an n-step return lets the critic see that (as in D4PG / Ape-X,
without off-policy correction). n = 1 gives the plain one-step transitions of eq. (9).

The window holds, per env, the n most recent one-step transitions, oldest first (env axis
first so it shards like the env batch):
  obs [N, n, 7], action [N, n, 26], reward [N, n], next_obs [N, n, 7], terminated [N, n],
  done [N, n] (episode ended at that step: termination or time limit), valid [N, n] (bool).
Once it is full, each push yields the n-step transition that starts at its oldest step:
  R = sum_{k<=K} gamma^k r_k,  s' = next_obs_K,  terminated_K,  horizon = K + 1,
where K is the first step of the window at which the episode ended (else n - 1); steps after an
episode's end belong to the next episode and are left out. The TD target then bootstraps with
gamma^horizon (losses.td_target).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from salamander_mjx.ddpg.replay import Transition


class Window(NamedTuple):
    obs: jax.Array  # [N, n, obs]
    action: jax.Array  # [N, n, act]
    reward: jax.Array  # [N, n]
    next_obs: jax.Array  # [N, n, obs]
    terminated: jax.Array  # [N, n]
    done: jax.Array  # [N, n]
    valid: jax.Array  # [N, n] bool
    count: jax.Array  # int32 [] pushes so far (saturates at n)


def window_init(n: int, num_envs: int, obs_size: int, action_size: int) -> Window:
    if n < 1:
        raise ValueError(f"n_step={n}: must be >= 1")
    z = lambda *s: jnp.zeros((num_envs, n, *s), jnp.float32)  # noqa: E731
    return Window(z(obs_size), z(action_size), z(), z(obs_size), z(), z(), jnp.zeros((num_envs, n), bool),
                  jnp.zeros((), jnp.int32))


def window_push(w: Window, tr: Transition, done: jax.Array, valid: jax.Array) -> Window:
    """Append one batched step (tr fields [N, ...], done [N], valid [N] bool), dropping the oldest."""
    shift = lambda old, new: jnp.concatenate([old[:, 1:], new[:, None].astype(old.dtype)], axis=1)  # noqa: E731
    n = w.reward.shape[1]
    return Window(shift(w.obs, tr.obs), shift(w.action, tr.action), shift(w.reward, tr.reward),
                  shift(w.next_obs, tr.next_obs), shift(w.terminated, tr.terminated), shift(w.done, done),
                  shift(w.valid, valid), jnp.minimum(w.count + 1, n))


def window_transition(w: Window, gamma) -> tuple[Transition, jax.Array]:
    """The n-step transition starting at the window's oldest step, per env, and its validity [N]
    (False until the window is full, or when any step it sums was invalid)."""
    n = w.reward.shape[1]
    ended_before = jnp.concatenate([jnp.zeros_like(w.done[:, :1]), jnp.cumsum(w.done, axis=1)[:, :-1]], axis=1)
    alive = (ended_before == 0).astype(jnp.float32)  # [N, n] step k is still in the first episode
    disc = jnp.asarray(gamma, jnp.float32) ** jnp.arange(n, dtype=jnp.float32)
    ret = jnp.sum(alive * disc * w.reward, axis=1)
    last = (jnp.sum(alive, axis=1) - 1).astype(jnp.int32)  # K
    take = lambda x: jnp.take_along_axis(x, last.reshape((-1, 1) + (1,) * (x.ndim - 2)), axis=1)[:, 0]  # noqa: E731
    tr = Transition(w.obs[:, 0], w.action[:, 0], ret, take(w.next_obs), take(w.terminated),
                    (last + 1).astype(jnp.float32))
    ok = (w.count >= n) & jnp.all(w.valid | (alive == 0), axis=1)
    return tr, ok
