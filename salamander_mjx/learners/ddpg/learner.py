"""One DDPG gradient update: critic (eq. 9-10) -> Adam, actor (eq. 5) -> Adam, soft targets."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from salamander_mjx import optim
from salamander_mjx.learners.ddpg import losses, networks
from salamander_mjx.learners.ddpg.replay import Transition


class DDPGState(NamedTuple):
    actor: list
    critic: list
    target_actor: list
    target_critic: list
    actor_opt: optim.AdamState
    critic_opt: optim.AdamState
    anchor: list  # frozen copy of the initial (pre-trained) actor, for `Hyperparams.anchor_weight`


class Hyperparams(NamedTuple):
    """Dynamic (traced) hyper-parameters: can be vmapped over for sweeps. No defaults: the values
    come from `DDPGConfig` (`learners.ddpg.train.hyperparams`), the one place they are set."""

    actor_lr: float
    critic_lr: float
    gamma: float
    tau: float
    anchor_weight: float  # scalar or [act] (one weight per action dimension); 0: plain DDPG
    anchor_weight_untaught: object = None  # None (= anchor_weight) or scalar / [act] at states the
    # pre-training set does not cover (`update`'s `taught`)


def init(
    key: jax.Array, obs_size: int, action_size: int, hidden=networks.HIDDEN, actor=None, n_critics: int = 1
) -> DDPGState:
    """Fresh networks (or the given actor, e.g. from supervised pre-training); targets are copies.
    n_critics 2: a critic pair for clipped double-Q targets (TD3); 1 is DDPG."""
    ka, kc = jax.random.split(key)
    actor = networks.actor_init(ka, obs_size, action_size, hidden) if actor is None else actor
    critic = networks.critic_init(kc, obs_size, action_size, hidden, n_critics)
    copy = lambda t: jax.tree.map(jnp.array, t)  # noqa: E731
    return DDPGState(
        actor, critic, copy(actor), copy(critic), optim.adam_init(actor), optim.adam_init(critic), copy(actor)
    )


def actor_trains(update_index, warmup_updates: int):
    """Whether gradient update number `update_index` (0-based, counted over the run; may be traced)
    trains the actor: not during the first `warmup_updates` (critic warm-up)."""
    return update_index >= warmup_updates


def update(state: DDPGState, batch: Transition, hp: Hyperparams, heads, train_actor=True, taught=None):
    """Returns (new state, metrics {critic_loss, actor_loss, q_mean, q_max, actor_trained}).

    heads: the actor's static tanh-head mask (the env's `ActionSpec.tanh_heads`).
    train_actor: bool (may be traced). When false only the critic and its target learn; the actor,
    its Adam state and its target are returned unchanged and their gradient is not computed (a
    critic warm-up, so that an untrained critic's gradient does not pull the pre-trained actor away
    from its gait). q_mean / q_max: the first critic on the batch before this update (the values
    its loss was taken on); actor_loss is 0 where the actor did not train (`actor_trained`).
    taught: [batch] 1 where the pre-training set covers the state (the env's `pretrain_coverage`),
    for `hp.anchor_weight_untaught`; None: `hp.anchor_weight` everywhere."""
    y = jax.lax.stop_gradient(
        losses.td_target(batch, state.target_actor, state.target_critic, hp.gamma, heads)
    )
    (c_loss, q), c_grad = jax.value_and_grad(losses.critic_loss_and_values, has_aux=True)(
        state.critic, batch, y
    )
    critic, critic_opt = optim.adam_update(c_grad, state.critic_opt, state.critic, hp.critic_lr)

    def actor_step(_):
        a_loss, a_grad = jax.value_and_grad(losses.actor_loss)(
            state.actor, critic, batch.obs, heads, state.anchor, hp.anchor_weight, taught,
            hp.anchor_weight_untaught,
        )
        actor, actor_opt = optim.adam_update(a_grad, state.actor_opt, state.actor, hp.actor_lr)
        return actor, actor_opt, optim.soft_update(state.target_actor, actor, hp.tau), a_loss

    def actor_kept(_):
        return state.actor, state.actor_opt, state.target_actor, jnp.zeros((), jnp.float32)

    if isinstance(train_actor, bool):
        actor, actor_opt, target_actor, a_loss = (actor_step if train_actor else actor_kept)(None)
    else:  # traced: only the taken branch runs
        actor, actor_opt, target_actor, a_loss = jax.lax.cond(train_actor, actor_step, actor_kept, None)
    target_critic = optim.soft_update(state.target_critic, critic, hp.tau)
    q0 = q[0]
    metrics = {
        "critic_loss": c_loss,
        "actor_loss": a_loss,
        "q_mean": jnp.mean(q0),
        "q_max": jnp.max(q0),
        "actor_trained": jnp.asarray(train_actor, jnp.float32),
    }
    return DDPGState(actor, critic, target_actor, target_critic, actor_opt, critic_opt, state.anchor), metrics
