"""Evaluation: several policies on paired starts in one batch; outcomes from the env; the rollout engine."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import cpg, policy, rollout
from salamander_mjx.learners.ddpg import networks


def _cfg():
    """The smoke config (0.02 s steps, 0.2 s episodes, random start phases): the evaluations below
    have the shapes of the smoke run's own (train.eval_episodes, curve_episodes), so they reuse the
    programs its final evaluation and learning curve compiled."""
    return sm.load_config("smoke")


def test_evaluating_policies_together_equals_each_alone():
    """evaluate([actor, fixed gait, terrain switch]) (the smoke run's final evaluation) gives each
    policy the same starts and the same results as evaluating it alone."""
    cfg = _cfg()
    actor = networks.actor_init(jax.random.PRNGKey(3), 7, 26)
    actor = policy.actor(jax.tree.map(lambda w: 30.0 * w, actor))  # outputs far from 0: the policies differ
    fixed, switch = policy.load("paper_ground"), policy.load("best_switch")
    n = cfg.train.eval_episodes
    both = sm.evaluate(cfg, [actor, fixed, switch], n)
    alone = [sm.evaluate(cfg, actor, n), sm.evaluate(cfg, fixed, n), sm.evaluate(cfg, switch, n)]
    for b, a in zip(both, alone):
        np.testing.assert_allclose(b["progress"], a["progress"], rtol=0, atol=1e-5)
        np.testing.assert_array_equal(b["reached"], a["reached"])
        np.testing.assert_allclose(b["mean_params_ground"], a["mean_params_ground"], rtol=1e-5)
        np.testing.assert_allclose(b["trace"]["xy"], a["trace"]["xy"], rtol=0, atol=1e-5)
    for b in both:  # every episode has exactly one outcome
        assert sum(b["outcome"].values()) == pytest.approx(1.0)
        assert set(b["outcome"]) == set(sm.evaluation.OUTCOME_KEYS)
        assert b["outcome"]["time_limit"] == 1.0  # 0.2 s from the line: nothing else can happen
        assert b["flipped_rate"] == 0.0 and b["flipped"].shape == (n,)  # 0.3 s from rest: upright
    assert np.abs(both[0]["mean_params_ground"] - both[1]["mean_params_ground"]).max() > 1e-2
    np.testing.assert_allclose(both[1]["mean_params_ground"], cpg.PAPER_GROUND, rtol=1e-5, atol=1e-6)


def test_evaluation_is_reproducible():
    """The same policy and seed give identical figures; another seed gives other starts."""
    cfg = _cfg()
    n = cfg.train.eval_episodes  # test_evaluating_policies_together_equals_each_alone's rollout
    a, b = sm.evaluate(cfg, policy.load("paper_ground"), n), sm.evaluate(cfg, policy.load("paper_ground"), n)
    np.testing.assert_array_equal(a["progress"], b["progress"])
    c = sm.evaluate(
        sm.load_config("smoke", ["seed=1"]),
        policy.load("paper_ground"),
        n,
    )
    assert not np.array_equal(a["progress"], c["progress"])


def test_reached_outcome_and_time_to_target():
    """A target line 0.1 m ahead on firm ground: every episode reaches it; its time to target is
    the end of the first step whose girdle y is past the line (from the trace)."""
    cfg = sm.load_config(
        "default",
        [
            "sim.ctrl_dt=0.1",
            "task.episode_length_s=10",
            "task.target_distance=0.1",
            "terrain.mud_start=100",
            "terrain.mud_end=200",
        ],
    )
    ev = sm.evaluate(cfg, policy.load("paper_ground"), 2)
    assert ev["success_rate"] == 1.0 and ev["outcome"]["reached"] == 1.0
    y = ev["trace"]["xy"][:, :, 1]
    first = np.array([np.argmax(y[:, i] >= 0.1) for i in range(2)])
    np.testing.assert_allclose(ev["time_to_target"], (first + 1) * 0.1, rtol=1e-6)
    assert sm.evaluation.binomial_se(0.5, 64) == pytest.approx(0.0625)


def test_rollout_engine_records_reduces_and_unpads():
    """rollout.run: records [T, N, ...], a reducer's sum equals the records' sum, and an odd
    batch (padded to the devices inside) comes back with exactly its envs."""
    cfg = _cfg()
    env = rollout.env_for(cfg)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    res = rollout.run(
        env, policy.load("paper_ground"), 5, keys=keys, record=_reward, reduce=(_zero, _add), initial=_y
    )
    assert res.records.shape == (5, 3) and res.summary.shape == (3,) and res.initial.shape == (3,)
    np.testing.assert_allclose(res.summary, res.records.sum(axis=0), rtol=1e-6)


def _reward(step):
    return step.next.reward


def _zero(s0):
    return jnp.zeros_like(s0.reward)


def _add(acc, step):
    return acc + step.next.reward


def _y(s0):
    return sm.env.girdle_y(s0.obs)


def test_policy_descriptions_are_validated_before_compiling(tmp_path):
    with pytest.raises(ValueError, match="drive=9.0: allowed"):
        policy.fixed(np.where(np.arange(26) == cpg.PARAM_NAMES.index("drive"), 9.0, cpg.PAPER_GROUND))
    with pytest.raises(ValueError, match="neither a run directory nor a checkpoint"):
        policy.load(str(tmp_path / "nope"))
    with pytest.raises(ValueError, match="holds no checkpoint"):
        policy.load(str(tmp_path))
    sw = policy.load("paper_switch")
    assert sw.kind == "by_terrain" and sw.params.shape == (2, 26)
    obs = jnp.stack([sm.env.make_observation(jnp.int32(k), jnp.zeros(2), jnp.zeros(2)) for k in (0, 1)])
    a = policy.act(sw, obs)
    np.testing.assert_allclose(
        np.asarray(cpg.from_action(a)), np.stack([cpg.PAPER_GROUND, cpg.PAPER_MUD]), rtol=1e-5, atol=1e-5
    )
    best = policy.load("best_switch")  # Table 1 ground column, only the drive changed in mud
    expect = np.stack([cpg.PAPER_GROUND, cpg.PAPER_GROUND])
    expect[1, cpg.PARAM_NAMES.index("drive")] = policy.BEST_SWITCH_MUD_DRIVE
    np.testing.assert_allclose(
        np.asarray(cpg.from_action(policy.act(best, obs))), expect, rtol=1e-5, atol=1e-5
    )


def test_trace_limb_angles_are_cumulative_at_one_second_control_steps():
    """A limb turns ~3.8 rad per 1 s control step on ground (more than pi): the trace's limb angles
    must be MuJoCo's own continuous hinge angles, not samples unwrapped (which alias to ~-2.5 rad
    per step, the wrong way round)."""
    from salamander_mjx import analysis

    cfg = sm.load_config("default", ["sim.backend=mjx", "task.reset_phase_noise=0",
                                     "task.reset_limb_jitter=0"])
    tr = analysis.trace(cfg, "paper_ground", 4.0)
    assert cfg.sim.ctrl_dt == 1.0 and tr["joints"].shape == (5, 10)
    t, sp = cpg.simulate(cpg.PAPER_GROUND, 4.0, cfg.sim.sim_dt)
    want = sp[-1, 6:] - sp[0, 6:]  # the limb setpoints' advance over 4 s [rad]
    got = tr["joints"][-1, 6:] - tr["joints"][0, 6:]
    assert np.all(np.abs(want) > 4 * np.pi)  # > pi per control step: unwrapping would alias
    np.testing.assert_allclose(got, want, atol=2.5)  # the limbs track their oscillators on ground
    assert tr["qpos"].shape[0] == 5 and tr["qpos"].shape[1] > 10  # every position, for render.frames
