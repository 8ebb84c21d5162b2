"""DDPG building blocks: Adam, soft update, replay buffer, TD target, policy gradient direction."""

import collections

import jax
import jax.numpy as jnp
import numpy as np
import optax  # test-only reference
import pytest

from salamander_mjx import optim
from salamander_mjx.learners.ddpg import learner, losses, networks, noise, replay
from salamander_mjx.env import ACTION_SPEC

H = ACTION_SPEC.tanh_heads  # the actor's output heads (static)
PAPER_HP = learner.Hyperparams(actor_lr=1e-4, critic_lr=1e-3, gamma=0.99, tau=1e-3, anchor_weight=0.0)
"""The paper's learning rates, discount and target rate, no anchor (Hyperparams has no defaults)."""


def _update(st, b, hp, train_actor=True):
    return learner.update(st, b, hp, H, train_actor)


def _tree(key):
    k1, k2 = jax.random.split(key)
    return {"a": jax.random.normal(k1, (3, 4)), "b": [jax.random.normal(k2, (5,))]}


def test_adam_first_step_closed_form():
    p = _tree(jax.random.PRNGKey(0))
    g = jax.tree.map(lambda x: 0.5 * x + 0.1, p)
    new, st = optim.adam_update(g, optim.adam_init(p), p, lr=1e-3)
    # Step 1: m_hat = g, v_hat = g^2 -> delta = -lr g / (|g| + eps)
    expected = jax.tree.map(lambda x, gg: x - 1e-3 * gg / (jnp.abs(gg) + 1e-8), p, g)
    for a, b in zip(jax.tree.leaves(new), jax.tree.leaves(expected)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    assert st.count.dtype == jnp.int32 and int(st.count) == 1


def test_adam_matches_optax_over_100_steps():
    p = _tree(jax.random.PRNGKey(1))
    ours, st = p, optim.adam_init(p)
    ref_opt = optax.adam(3e-3, b1=0.9, b2=0.999, eps=1e-8)
    ref, ref_st = p, ref_opt.init(p)
    key = jax.random.PRNGKey(2)
    for _ in range(100):
        key, k = jax.random.split(key)
        g = jax.tree.map(lambda x: jax.random.normal(k, x.shape), p)
        ours, st = optim.adam_update(g, st, ours, 3e-3)
        upd, ref_st = ref_opt.update(g, ref_st, ref)
        ref = optax.apply_updates(ref, upd)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(ref)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_adam_minimises_a_parabola():
    p = {"x": jnp.array([3.0, -2.0])}
    st = optim.adam_init(p)
    step = jax.jit(
        lambda p, st: optim.adam_update(jax.grad(lambda q: jnp.sum((q["x"] - 1.0) ** 2))(p), st, p, 0.05)
    )
    for _ in range(500):
        p, st = step(p, st)
    np.testing.assert_allclose(np.asarray(p["x"]), [1.0, 1.0], atol=3e-2)


@pytest.mark.parametrize("tau", [1e-3, 0.3, 1.0])
def test_soft_update_closed_form(tau):
    online, target = _tree(jax.random.PRNGKey(3)), _tree(jax.random.PRNGKey(4))
    t = target
    for _ in range(7):
        t = optim.soft_update(t, online, tau)
    expected = jax.tree.map(lambda o, t0: o + (1 - tau) ** 7 * (t0 - o), online, target)
    for a, b in zip(jax.tree.leaves(t), jax.tree.leaves(expected)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def _batch(rng, n, start):
    r = np.arange(start, start + n, dtype=np.float32)
    return replay.Transition(
        np.tile(r[:, None], (1, 7)),
        np.tile(r[:, None], (1, 26)),
        r,
        np.tile(r[:, None], (1, 7)),
        np.zeros(n, np.float32),
    )


def test_replay_ring_buffer_against_deque_model():
    cap = 10
    st = replay.replay_init(cap, 7, 26)
    model = collections.deque(maxlen=cap)
    start = 0
    rng = np.random.default_rng(0)
    for n in (3, 4, 5, 1, 6, 2):
        b = _batch(rng, n, start)
        bad = rng.random(n) < 0.3  # some non-finite transitions: must be dropped
        rew = b.reward.copy()
        rew[bad] = np.nan
        b = b._replace(reward=rew)
        st = replay.replay_add(st, jax.tree.map(jnp.asarray, b))
        model.extend(float(x) for x in np.arange(start, start + n)[~bad])
        start += n
        assert int(st.size) == len(model)
        stored = (
            sorted(np.asarray(st.data.reward)[: int(st.size)].tolist())
            if int(st.size) < cap
            else sorted(np.asarray(st.data.reward).tolist())
        )
        assert stored == sorted(model)
        assert np.all(np.isfinite(np.asarray(st.data.reward)))
    s = replay.replay_sample(st, jax.random.PRNGKey(0), 500)
    assert set(np.asarray(s.reward).tolist()) <= set(model)


def test_replay_rejects_oversize_batch():
    st = replay.replay_init(4, 7, 26)
    with pytest.raises(ValueError, match="batch of 5 transitions exceeds capacity 4"):
        replay.replay_add(st, jax.tree.map(jnp.asarray, _batch(None, 5, 0)))


def test_td_target_by_hand():
    key = jax.random.PRNGKey(5)
    actor, critic = networks.actor_init(key, 7, 26, (8,)), networks.critic_init(key, 7, 26, (8,))
    obs = jnp.ones((2, 7))
    b = replay.Transition(obs, jnp.zeros((2, 26)), jnp.array([1.0, 2.0]), obs, jnp.array([0.0, 1.0]))
    q_next = networks.critic_apply(critic, obs, networks.actor_apply(actor, obs, H))
    y = losses.td_target(b, actor, critic, 0.99, H)
    np.testing.assert_allclose(np.asarray(y), [1.0 + 0.99 * float(q_next[0]), 2.0], rtol=1e-6)


def test_actor_output_heads_and_range():
    actor = networks.actor_init(jax.random.PRNGKey(6), 7, 26)
    a = networks.actor_apply(actor, 100.0 * jax.random.normal(jax.random.PRNGKey(7), (64, 7)), H)
    assert a.shape == (64, 26) and float(jnp.max(jnp.abs(a))) <= 1.0


def test_actor_update_follows_critic_gradient_only():
    """With a linear critic Q = c . a, the actor moves its action along sign(c); the critic is
    not changed by the actor step."""
    key = jax.random.PRNGKey(8)
    st = learner.init(key, 7, 26, hidden=(16,))
    c = jnp.where(jnp.arange(26) % 2 == 0, 1.0, -1.0)
    lin = [{"w": jnp.concatenate([jnp.zeros((7, 1)), c[:, None]]), "b": jnp.zeros(1)}]
    obs = jax.random.normal(key, (32, 7))
    a0 = networks.actor_apply(st.actor, obs, H)
    g = jax.grad(losses.actor_loss)(st.actor, lin, obs, H)
    actor, _ = optim.adam_update(g, optim.adam_init(st.actor), st.actor, 1e-2)
    moved = jnp.mean(networks.actor_apply(actor, obs, H) - a0, axis=0)
    assert np.all(np.sign(np.asarray(moved)) == np.sign(np.asarray(c)))


def _random_batch(key, n=32):
    k = jax.random.split(key, 3)
    return replay.Transition(
        jax.random.normal(k[0], (n, 7)),
        jnp.tanh(jax.random.normal(k[1], (n, 26))),
        jax.random.normal(k[2], (n,)),
        jax.random.normal(k[0], (n, 7)) + 1.0,
        jnp.zeros(n),
    )


@pytest.mark.parametrize("traced", [True, False])
@pytest.mark.parametrize("train_actor", [False, True])
def test_critic_warmup_freezes_the_actor_side(train_actor, traced):
    """update(..., train_actor=False) trains the critic and its target only; the actor, its Adam
    state and its target come back bitwise unchanged (True: all of them move); the same whether
    the flag is traced (lax.cond) or a Python bool, and both give the same critic."""
    key = jax.random.PRNGKey(10)
    st = learner.init(key, 7, 26, hidden=(16,))
    b = _random_batch(key)
    if traced:
        new, m = jax.jit(_update)(st, b, PAPER_HP, jnp.asarray(train_actor))
    else:
        new, m = jax.jit(_update, static_argnums=3)(st, b, PAPER_HP, train_actor)
    same = lambda x, y: all(np.array_equal(a, c) for a, c in zip(jax.tree.leaves(x), jax.tree.leaves(y)))  # noqa: E731
    assert not same(new.critic, st.critic) and not same(new.target_critic, st.target_critic)
    for name in ("actor", "actor_opt", "target_actor"):
        assert same(getattr(new, name), getattr(st, name)) == (not train_actor), name
    assert float(m["actor_trained"]) == float(train_actor)
    assert (float(m["actor_loss"]) == 0.0) == (not train_actor)
    ref, _ = jax.jit(_update)(st, b, PAPER_HP, jnp.asarray(not train_actor))
    np.testing.assert_allclose(
        np.asarray(new.critic[0]["w"]), np.asarray(ref.critic[0]["w"]), rtol=1e-6, atol=1e-7
    )


def test_update_metrics_are_the_critic_on_the_batch_before_the_update():
    """q_mean / q_max: the first critic's Q(s, a) on the batch, before its Adam step."""
    key = jax.random.PRNGKey(12)
    st = learner.init(key, 7, 26, hidden=(16,), n_critics=2)
    b = _random_batch(jax.random.PRNGKey(13), 64)
    _, m = _update(st, b, PAPER_HP, True)
    q = np.asarray(networks.critic_apply(st.critic, b.obs, b.action))
    np.testing.assert_allclose(float(m["q_mean"]), q.mean(), rtol=1e-5)
    np.testing.assert_allclose(float(m["q_max"]), q.max(), rtol=1e-5)


def test_actor_trains_after_the_critic_warmup():
    """actor_trains: never during the critic warm-up, then on every update; traced or not."""
    idx = np.arange(12)
    np.testing.assert_array_equal(learner.actor_trains(idx, 4), idx >= 4)
    np.testing.assert_array_equal(
        np.asarray(jax.jit(lambda i: learner.actor_trains(i, 3))(jnp.asarray(idx))), idx >= 3
    )


def test_anchor_term_pulls_the_actor_back_to_its_pre_trained_outputs():
    """With a flat critic (no policy gradient) the anchored actor loss is lambda * mean sum
    (mu - mu0)^2 and Adam steps shrink the distance to the anchor; lambda = 0 is plain DDPG."""
    key = jax.random.PRNGKey(11)
    st = learner.init(key, 7, 26, hidden=(16,))
    obs = jax.random.normal(key, (64, 7))
    flat = [{"w": jnp.zeros((33, 1)), "b": jnp.zeros(1)}]
    moved = jax.tree.map(lambda x: x + 0.3, st.actor)
    dist = lambda p: float(
        jnp.mean(
            jnp.sum((networks.actor_apply(p, obs, H) - networks.actor_apply(st.anchor, obs, H)) ** 2, -1)
        )
    )  # noqa: E731
    np.testing.assert_allclose(
        float(losses.actor_loss(moved, flat, obs, H, st.anchor, 2.0)), 2.0 * dist(moved), rtol=1e-5
    )
    assert float(losses.actor_loss(moved, flat, obs, H, st.anchor, 0.0)) == 0.0
    p, opt = moved, optim.adam_init(moved)
    for _ in range(50):
        g = jax.grad(losses.actor_loss)(p, flat, obs, H, st.anchor, 2.0)
        p, opt = optim.adam_update(g, opt, p, 1e-2)
    assert dist(p) < 0.2 * dist(moved)


def test_anchor_on_the_drive_in_mud_only_where_pretraining_taught_it():
    """`ddpg.anchor_drive_mud_factor`: at mud states (the env's `pretrain_coverage` 0) the drive's
    anchor weight is anchor_weight x that factor, on firm ground it is unchanged, and the other 25
    weights are the same on both; the loss is the per-state weighted sum. Equal factors give no
    untaught weight at all (course v2's learner), and so does no anchor (the paper's)."""
    import salamander_mjx as sm
    from salamander_mjx.learners.ddpg import train as ddpg_train
    from salamander_mjx.env import SalamanderEnv, make_observation

    drive = ACTION_SPEC.exploration
    for name in ("mud_v2", "paper"):
        assert ddpg_train.hyperparams(sm.load_config(name), ACTION_SPEC).anchor_weight_untaught is None
    default = ddpg_train.hyperparams(sm.load_config("default"), ACTION_SPEC)
    assert float(default.anchor_weight_untaught[drive]) == 0.0  # the default: no anchor on the mud drive
    assert float(default.anchor_weight[drive]) == 0.25
    cfg = sm.load_config("default", ["ddpg.anchor_weight=0.5", "ddpg.anchor_drive_mud_factor=0.2"])
    hp = ddpg_train.hyperparams(cfg, ACTION_SPEC)
    w, wu = np.asarray(hp.anchor_weight), np.asarray(hp.anchor_weight_untaught)
    np.testing.assert_array_equal(w, 0.5)
    assert wu[drive] == pytest.approx(0.1)
    np.testing.assert_array_equal(np.delete(wu, drive), 0.5)

    xy, v = jnp.array([0.1, 2.0]), jnp.array([0.0, 0.1])
    obs = jnp.stack([make_observation(jnp.int32(k), xy, v) for k in (0, 1, 0, 1)])
    taught = SalamanderEnv.pretrain_coverage(obs)
    np.testing.assert_array_equal(np.asarray(taught), [1.0, 0.0, 1.0, 0.0])
    key = jax.random.PRNGKey(3)
    st = learner.init(key, 7, 26, hidden=(16,))
    flat = [{"w": jnp.zeros((33, 1)), "b": jnp.zeros(1)}]
    moved = jax.tree.map(lambda x: x + 0.3, st.actor)
    diff2 = (networks.actor_apply(moved, obs, H) - networks.actor_apply(st.anchor, obs, H)) ** 2
    per_state = np.where(np.asarray(taught)[:, None] > 0, w, wu)
    np.testing.assert_allclose(
        float(losses.actor_loss(moved, flat, obs, H, st.anchor, hp.anchor_weight, taught, wu)),
        float(np.mean(np.sum(per_state * np.asarray(diff2), -1))),
        rtol=1e-5,
    )
    # A lighter anchor on the mud drive than on the ground drive changes the loss.
    assert float(losses.actor_loss(moved, flat, obs, H, st.anchor, hp.anchor_weight, taught, wu)) < float(
        losses.actor_loss(moved, flat, obs, H, st.anchor, hp.anchor_weight)
    )


def test_anchor_weight_per_dimension_frees_the_drive_only():
    """`ddpg.anchor_drive_factor` = 0 gives a [26] weight that is 0 on the drive and anchor_weight
    elsewhere; with it the anchor's gradient on the drive output is 0 and the loss is the weighted
    sum over the other outputs."""
    import salamander_mjx as sm
    from salamander_mjx.learners.ddpg import train as ddpg_train

    cfg = sm.load_config("default", ["ddpg.anchor_weight=0.5", "ddpg.anchor_drive_factor=0"])
    w = np.asarray(ddpg_train.hyperparams(cfg, ACTION_SPEC).anchor_weight)
    drive = ACTION_SPEC.exploration
    assert w.shape == (26,) and w[drive] == 0.0
    np.testing.assert_array_equal(np.delete(w, drive), 0.5)
    cfg3 = sm.load_config("default", ["ddpg.anchor_weight=0.2", "ddpg.anchor_drive_factor=3"])
    w3 = np.asarray(ddpg_train.hyperparams(cfg3, ACTION_SPEC).anchor_weight)
    assert w3[drive] == pytest.approx(0.6) and w3[0] == pytest.approx(0.2)

    key = jax.random.PRNGKey(12)
    st = learner.init(key, 7, 26, hidden=(16,))
    obs = jax.random.normal(key, (64, 7))
    flat = [{"w": jnp.zeros((33, 1)), "b": jnp.zeros(1)}]
    moved = jax.tree.map(lambda x: x + 0.3, st.actor)
    diff2 = (networks.actor_apply(moved, obs, H) - networks.actor_apply(st.anchor, obs, H)) ** 2
    assert float(jnp.mean(diff2[:, drive])) > 1e-4  # the drive output did move
    np.testing.assert_allclose(
        float(losses.actor_loss(moved, flat, obs, H, st.anchor, jnp.asarray(w))),
        float(jnp.mean(jnp.sum(0.5 * jnp.delete(diff2, drive, axis=1), -1))),
        rtol=1e-5,
    )
    # d loss / d (drive output) = 0: the gradient through the drive head alone vanishes.
    a0 = networks.actor_apply(st.anchor, obs, H)
    a = networks.actor_apply(moved, obs, H)
    g = jax.grad(lambda aa: jnp.mean(jnp.sum(jnp.asarray(w) * (aa - a0) ** 2, -1)))(a)
    assert float(jnp.max(jnp.abs(g[:, drive]))) == 0.0
    assert float(jnp.max(jnp.abs(jnp.delete(g, drive, axis=1)))) > 0.0


def test_ou_noise_mean_reverts_to_mu():
    x = jnp.zeros((2000, 1))
    key = jax.random.PRNGKey(9)
    for _ in range(400):  # 40 s at dt 0.1, beta 0.5: well past 1 / beta
        key, k = jax.random.split(key)
        x = noise.ou_step(x, k, 0.3, 0.5, 0.1, 0.1)
    np.testing.assert_allclose(float(jnp.mean(x)), 0.3, atol=0.01)
    np.testing.assert_allclose(float(jnp.std(x)), 0.1 / np.sqrt(2 * 0.5), rtol=0.1)  # stationary std


def test_critic_pair_td_target_takes_the_smaller_target_q():
    """Clipped double-Q: with two target critics, y bootstraps from min(Q'_1, Q'_2); the critic
    loss is the sum of both critics' losses; the actor follows the first critic."""
    key = jax.random.PRNGKey(11)
    actor = networks.actor_init(key, 7, 26, (8,))
    pair = networks.critic_init(key, 7, 26, (8,), n_critics=2)
    assert networks.num_critics(pair) == 2
    obs = jax.random.normal(key, (5, 7))
    b = replay.Transition(obs, jnp.zeros((5, 26)), jnp.arange(5.0), obs, jnp.zeros(5))
    a_next = networks.actor_apply(actor, obs, H)
    q1, q2 = (networks.critic_apply(jax.tree.map(lambda x, i=i: x[i], pair), obs, a_next) for i in (0, 1))
    assert not np.allclose(np.asarray(q1), np.asarray(q2))  # independent initialisations
    y = losses.td_target(b, actor, pair, 0.9, H)
    np.testing.assert_allclose(np.asarray(y), np.arange(5.0) + 0.9 * np.minimum(q1, q2), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(
        np.asarray(networks.critic_apply(pair, obs, a_next)), np.asarray(q1), rtol=1e-6
    )
    yc = jnp.ones(5)
    l1, l2 = (float(losses.critic_loss(jax.tree.map(lambda x, i=i: x[i], pair), b, yc)) for i in (0, 1))
    np.testing.assert_allclose(float(losses.critic_loss(pair, b, yc)), l1 + l2, rtol=1e-6)


def test_update_with_a_critic_pair_trains_both():
    key = jax.random.PRNGKey(12)
    st = learner.init(key, 7, 26, hidden=(16,), n_critics=2)
    k = jax.random.split(key, 3)
    b = replay.Transition(
        jax.random.normal(k[0], (32, 7)),
        jnp.tanh(jax.random.normal(k[1], (32, 26))),
        jax.random.normal(k[2], (32,)),
        jax.random.normal(k[0], (32, 7)),
        jnp.zeros(32),
    )
    new, m = jax.jit(_update)(st, b, PAPER_HP)
    for i in (0, 1):
        assert not np.array_equal(np.asarray(new.critic[0]["w"][i]), np.asarray(st.critic[0]["w"][i]))
    assert jax.tree.map(jnp.shape, new) == jax.tree.map(jnp.shape, st) and np.isfinite(
        float(m["critic_loss"])
    )
