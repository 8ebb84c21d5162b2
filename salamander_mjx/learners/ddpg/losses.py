"""DDPG losses: the TD target and critic loss of eq. (9)-(10) and the actor objective of eq. (4).

`heads` everywhere is the actor's static tanh-head mask (`networks.actor_apply`)."""

from __future__ import annotations

import jax.numpy as jnp

from salamander_mjx.learners.ddpg import networks
from salamander_mjx.learners.ddpg.replay import Transition


def td_target(batch: Transition, target_actor, target_critic, gamma, heads) -> jnp.ndarray:
    """y = r + gamma (1 - terminated) Q'(s', mu'(s')), eq. (9): time-limit truncation bootstraps
    (it is not stored as termination), termination does not. With a critic pair, Q' is the
    smaller of the two target critics (clipped double-Q, TD3)."""
    a_next = networks.actor_apply(target_actor, batch.next_obs, heads)
    q_next = jnp.min(networks.critic_values(target_critic, batch.next_obs, a_next), axis=0)
    discount = jnp.where(batch.terminated > 0, 0.0, gamma)  # terminated is 0 or 1
    return batch.reward + discount * q_next


def critic_loss(critic, batch: Transition, y) -> jnp.ndarray:
    """L = mean (y - Q(s, a))^2, eq. (10), summed over the critics of a pair; y is a constant."""
    return critic_loss_and_values(critic, batch, y)[0]


def critic_loss_and_values(critic, batch: Transition, y):
    """(critic_loss, Q of every critic on the batch [n_critics, batch]): the values come free with
    the loss (for `jax.value_and_grad(..., has_aux=True)`)."""
    q = networks.critic_values(critic, batch.obs, batch.action)
    return jnp.sum(jnp.mean((y - q) ** 2, axis=-1)), q


def actor_loss(
    actor, critic, obs, heads, anchor=None, anchor_weight=0.0, taught=None, anchor_weight_untaught=None
) -> jnp.ndarray:
    """-mean Q(s, mu(s)): its gradient is the deterministic policy gradient of eq. (5).

    With an `anchor` actor (the frozen pre-trained one) and anchor_weight lambda > 0, adds
    lambda * mean_s sum_i (mu_i(s) - mu0_i(s))^2: a pull towards the pre-trained gait that the
    critic's gradient must outweigh (as in TD3+BC), so action dimensions about which the critic
    knows nothing do not drift under Adam's scale-free steps. lambda = 0 is plain DDPG.
    anchor_weight: a scalar or one weight per action dimension [act].
    taught [batch] (0..1) and anchor_weight_untaught (scalar or [act]): where given, the weight at a
    state is anchor_weight where taught is 1 (the pre-training set covers the state) and
    anchor_weight_untaught where it is 0 (the pre-trained outputs there are an extrapolation)."""
    a = networks.actor_apply(actor, obs, heads)
    loss = -jnp.mean(networks.critic_apply(critic, obs, a))
    if anchor is None:
        return loss
    a0 = networks.actor_apply(anchor, obs, heads)
    weight = jnp.asarray(anchor_weight)
    if taught is not None and anchor_weight_untaught is not None:
        untaught = jnp.asarray(anchor_weight_untaught)
        weight = untaught + taught[:, None] * (weight - untaught)  # [batch, act]
    return loss + jnp.mean(jnp.sum(weight * (a - a0) ** 2, axis=-1))
