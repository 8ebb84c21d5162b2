"""Brax's own training stack on the registered env: its wrappers and the agents' settings (PPO and
SAC train on it in tests/test_compare.py, whose `compare --quick` run trains them)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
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


def test_brax_agents_settings_match_the_ddpg_budget():
    """Both agents get the config's envs, env steps, discount and a curve point per DDPG curve
    point; SAC DDPG's batch, updates per env step, warm-up and tau; bad agents are refused."""
    from salamander_mjx import brax_agents

    cfg = sm.load_config("default")
    n, total = cfg.train.num_envs, cfg.train.total_env_steps  # 1024, 65536
    for agent in ("ppo", "sac"):
        kw = brax_agents.settings(agent, cfg)
        assert (kw["num_envs"], kw["num_timesteps"], kw["discounting"]) == (n, total, cfg.ddpg.gamma)
        assert kw["num_evals"] == 4 + 1 and kw["episode_length"] == 60
    sac = brax_agents.settings("sac", cfg)
    assert (sac["batch_size"], sac["grad_updates_per_step"], sac["min_replay_size"], sac["tau"]) == (
        256,
        256,
        5 * n,
        cfg.ddpg.tau,
    )
    ppo = brax_agents.settings("ppo", cfg)
    per_update = ppo["batch_size"] * ppo["num_minibatches"] * ppo["unroll_length"]
    assert per_update % n == 0 and total // per_update >= 8  # Brax's own constraint; >= 8 updates
    assert (sac["learning_rate"], ppo["entropy_cost"], ppo["unroll_length"]) == (3e-4, 1e-3, 4)
    with pytest.raises(ValueError, match="agent='td3'.*allowed ppo, sac"):
        brax_agents.settings("td3", cfg)


def test_brax_agents_run_the_c_backend_on_one_device():
    """sim.backend=c: Brax's pmap gets one device (the C batch has its own threads; over several
    devices the callbacks deadlocked); the MJX backend keeps every local device."""
    from salamander_mjx import brax_agents

    c, x = sm.load_config("default"), sm.load_config("default", ["sim.backend=mjx"])
    for agent in ("ppo", "sac"):
        assert brax_agents.settings(agent, c)["max_devices_per_host"] == 1
        assert brax_agents.settings(agent, x)["max_devices_per_host"] == jax.local_device_count()
    assert brax_agents.settings("ppo", c)["num_eval_envs"] == 1


def test_brax_agents_settings_come_from_the_brax_section():
    from salamander_mjx import brax_agents

    cfg = sm.load_config("default", ["brax.learning_rate=1e-3", "brax.ppo_unroll_length=8",
                                     "brax.ppo_updates_per_batch=2", "brax.ppo_entropy_cost=0.01",
                                     "brax.normalize_observations=false"])
    ppo, sac = brax_agents.settings("ppo", cfg), brax_agents.settings("sac", cfg)
    assert (ppo["learning_rate"], sac["learning_rate"]) == (1e-3, 1e-3)
    assert (ppo["unroll_length"], ppo["num_updates_per_batch"], ppo["entropy_cost"]) == (8, 2, 0.01)
    assert not ppo["normalize_observations"] and not sac["normalize_observations"]
    with pytest.raises(sm.config.ConfigError, match="brax.learning_rate=0.0: out of range"):
        sm.load_config("default", ["brax.learning_rate=0"])
