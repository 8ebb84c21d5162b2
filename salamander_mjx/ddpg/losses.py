"""DDPG losses: the TD target and critic loss of eq. (9)-(10) and the actor objective of eq. (4)."""

from __future__ import annotations

import jax.numpy as jnp

from salamander_mjx.ddpg import networks
from salamander_mjx.ddpg.replay import Transition


def td_target(batch: Transition, target_actor, target_critic, gamma) -> jnp.ndarray:
    """y = r + gamma (1 - terminated) Q'(s', mu'(s')): time-limit truncation bootstraps (it is not
    stored as termination), termination does not."""
    a_next = networks.actor_apply(target_actor, batch.next_obs)
    q_next = networks.critic_apply(target_critic, batch.next_obs, a_next)
    return batch.reward + gamma * (1.0 - batch.terminated) * q_next


def critic_loss(critic, batch: Transition, y) -> jnp.ndarray:
    """L = mean (y - Q(s, a))^2, eq. (10); y is treated as a constant."""
    q = networks.critic_apply(critic, batch.obs, batch.action)
    return jnp.mean((y - q) ** 2)


def actor_loss(actor, critic, obs) -> jnp.ndarray:
    """-mean Q(s, mu(s)): its gradient is the deterministic policy gradient of eq. (5)."""
    return -jnp.mean(networks.critic_apply(critic, obs, networks.actor_apply(actor, obs)))
