"""Episode starts: training resets along the course; evaluation from the line, several policies in one batch."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import cpg
from salamander_mjx.ddpg import networks
from salamander_mjx.ddpg import train as T


def test_evaluate_many_equals_each_policy_alone():
    """evaluate_many([actor, fixed gait]) gives each policy the same starts and the same results
    as evaluating it alone; the actor's weights may be passed as an argument or closed over."""
    cfg = sm.load_config("default", ["sim.ctrl_dt=0.02", "task.episode_length_s=0.3"])  # random start phases
    small_env = sm.make_env(cfg)
    actor = networks.actor_init(jax.random.PRNGKey(3), hidden=(16, 8))
    actor = jax.tree.map(lambda w: 30.0 * w, actor)  # outputs far from 0: the two policies differ
    fixed = jnp.asarray(cpg.to_action(cpg.PAPER_GROUND))
    n = 3
    both = T.evaluate_many(cfg, small_env, [(networks.actor_apply, actor),
                                            lambda o: jnp.broadcast_to(fixed, (o.shape[0], 26))], n)
    alone = [T.evaluate(cfg, small_env, lambda o: networks.actor_apply(actor, o), n),
             T.evaluate(cfg, small_env, (lambda f, o: jnp.broadcast_to(f, (o.shape[0], 26)), fixed), n)]
    for b, a in zip(both, alone):
        np.testing.assert_allclose(b["progress"], a["progress"], rtol=0, atol=1e-5)
        np.testing.assert_array_equal(b["reached"], a["reached"])
        np.testing.assert_allclose(b["mean_params_ground"], a["mean_params_ground"], rtol=1e-5)
        np.testing.assert_allclose(b["trace"]["xy"], a["trace"]["xy"], rtol=0, atol=1e-5)
    for b in both:  # every episode has exactly one outcome
        assert sum(b["outcome"].values()) == pytest.approx(1.0)
        assert set(b["outcome"]) == {"reached", "left_side", "behind", "bad_state", "time_limit"}
        assert b["flipped_rate"] == 0.0 and b["flipped"].shape == (n,)  # 0.3 s from rest: upright
    # The two policies really differ (else the slicing could be wrong unnoticed).
    assert np.abs(both[0]["mean_params_ground"] - both[1]["mean_params_ground"]).max() > 1e-2
    np.testing.assert_allclose(both[1]["mean_params_ground"], cpg.PAPER_GROUND, rtol=1e-5, atol=1e-6)


def test_training_starts_spread_along_the_course_when_asked():
    """train.reset_y_max > 0: the trainer's envs start at y ~ U(0, max) (seen at init); 0 keeps
    every env on the start line."""
    cfg = sm.load_config("smoke", ["train.num_envs=16", "ddpg.replay_capacity=64", "train.reset_y_max=3"])
    y = np.asarray(T.make_train(cfg).init(jax.random.PRNGKey(0)).env_state.obs[:, 4])
    line = np.asarray(T.make_train(sm.load_config("smoke", ["train.num_envs=16", "ddpg.replay_capacity=64"])
                                   ).init(jax.random.PRNGKey(0)).env_state.obs[:, 4])
    assert np.ptp(line) == 0.0
    d = y - line[0]
    assert d.min() >= 0.0 and d.max() < 3.0 and np.ptp(d) > 1.0


def test_privileged_critic_sees_the_features_and_the_actor_only_the_state():
    """ddpg.critic_state=privileged: the replay holds [7-d obs, CRITIC_FEATURES] per transition,
    the critic's input is 14 + 26, the actor's stays 7 and reads the first 7 of a replayed state."""
    from salamander_mjx.env import CRITIC_FEATURES

    over = ["train.num_envs=16", "ddpg.replay_capacity=64", "ddpg.warmup_steps=1", "ddpg.batch_size=8"]
    cfg = sm.load_config("smoke", over + ["ddpg.critic_state=privileged"])
    fns = T.make_train(cfg)
    ts = fns.init(jax.random.PRNGKey(0))
    k = 7 + len(CRITIC_FEATURES)
    assert ts.ddpg.critic[0]["w"].shape[0] == k + 26 and ts.ddpg.actor[0]["w"].shape[0] == 7
    ts, stats = jax.jit(fns.chunk)(ts)
    n = int(ts.replay.size)
    obs = np.asarray(ts.replay.data.obs[:n])
    assert obs.shape[1] == k and np.isfinite(obs).all() and np.isfinite(np.asarray(stats["critic_loss"])).all()
    left = obs[:, 7 + CRITIC_FEATURES.index("time_left")]
    assert 0.0 <= left.min() and left.max() == 1.0  # the first transitions start at reset
    up = obs[:, 7 + CRITIC_FEATURES.index("up_shoulder")]
    assert np.abs(up).max() <= 1.0 + 1e-5
    a = networks.actor_apply(ts.ddpg.actor, jnp.asarray(obs))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(networks.actor_apply(ts.ddpg.actor, jnp.asarray(obs[:, :7]))))
    plain = T.make_train(sm.load_config("smoke", over)).init(jax.random.PRNGKey(0))
    assert plain.replay.data.obs.shape[1] == 7 and plain.ddpg.critic[0]["w"].shape[0] == 7 + 26
