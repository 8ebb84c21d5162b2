"""Brax's own training stack on the registered env: its wrappers, PPO and SAC, unchanged."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax import envs
from brax.envs.wrappers import training as brax_wrappers

import salamander_mjx as sm
from tests.conftest import SMALL


@pytest.fixture(scope="module")
def tiny_cfg():
    return sm.load_config("default", SMALL)


def test_brax_auto_reset_restarts_the_episode_as_reset_does(tiny_cfg):
    """Brax's AutoResetWrapper restores only pipeline_state and obs; the env must restart its CPG
    and step count from them (physics time 0), so episode 2 repeats episode 1 from the same start."""
    env = brax_wrappers.wrap(sm.make_env(tiny_cfg), episode_length=3)
    a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (2, sm.cpg.N_PARAMS))
    step = jax.jit(env.step)
    s = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    first = []
    for t in range(6):
        s = step(s, a)
        first.append((np.asarray(s.obs), np.asarray(s.info["cpg"].phase), np.asarray(s.reward)))
        assert np.asarray(s.info["steps"]).dtype == np.float32  # Brax's counter, Brax's type
    # Steps 0-2 are episode 1 (done at step 2, then reset by the wrapper); steps 3-5 repeat them.
    assert np.all(np.asarray(s.done) == 1.0)
    for t in range(3):
        np.testing.assert_allclose(first[t + 3][0], first[t][0], atol=1e-6)
        np.testing.assert_allclose(first[t + 3][1], first[t][1], atol=1e-6)
        np.testing.assert_allclose(first[t + 3][2], first[t][2], atol=1e-5)
    assert int(np.asarray(s.info["episode_step"])[0]) == 3  # the env's own count, restarted


def _finite_tree(tree):
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(tree))


def test_brax_ppo_trains_on_the_registered_env(tiny_cfg):
    from brax.training.agents.ppo import train as ppo

    env = envs.get_environment("salamander", config=tiny_cfg)
    make_policy, params, metrics = ppo.train(
        environment=env,
        num_timesteps=64,
        episode_length=8,
        num_envs=4,
        batch_size=4,
        num_minibatches=1,
        unroll_length=4,
        num_updates_per_batch=1,
        num_evals=1,
        num_eval_envs=4,
        seed=0,
    )
    assert np.isfinite(float(metrics["eval/episode_reward"]))
    assert _finite_tree(params)
    act, _ = make_policy(params, deterministic=True)(jnp.zeros((1, sm.env.OBS_SIZE)), jax.random.PRNGKey(0))
    assert act.shape == (1, sm.cpg.N_PARAMS) and np.all(np.abs(np.asarray(act)) <= 1.0)


def test_brax_sac_trains_on_make_env(tiny_cfg):
    from brax.training.agents.sac import train as sac

    make_policy, params, metrics = sac.train(
        environment=sm.make_env(tiny_cfg),
        num_timesteps=64,
        episode_length=8,
        num_envs=4,
        batch_size=8,
        min_replay_size=16,
        max_replay_size=256,
        grad_updates_per_step=1,
        num_evals=1,
        num_eval_envs=4,
        seed=0,
    )
    assert np.isfinite(float(metrics["eval/episode_reward"]))
    assert _finite_tree(params)
    act, _ = make_policy(params, deterministic=True)(jnp.zeros((1, sm.env.OBS_SIZE)), jax.random.PRNGKey(0))
    assert act.shape == (1, sm.cpg.N_PARAMS) and np.all(np.abs(np.asarray(act)) <= 1.0)
