"""Brax's own training stack on the registered env: its wrappers, PPO and SAC, unchanged."""

import json
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training as brax_wrappers

import salamander_mjx as sm
from tests.conftest import SMALL

ROOT = pathlib.Path(__file__).resolve().parents[1]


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


def _train(agent: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "tests._brax_train", agent],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("agent", ["ppo", "sac"])
def test_brax_agent_trains_on_the_env(agent):
    """PPO on `envs.get_environment("salamander")`, SAC on `sm.make_env`: Brax's own trainers,
    unchanged, a few steps on a tiny config (each in its own process: tests/_brax_train.py)."""
    r = _train(agent)
    assert np.isfinite(r["eval_reward"]), r
    assert r["params_finite"], r
    assert r["action_shape"] == [1, sm.cpg.N_PARAMS] and r["action_max_abs"] <= 1.0, r
