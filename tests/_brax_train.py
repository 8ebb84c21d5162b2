"""Helper of tests/test_brax.py: train one of Brax's agents on the env in a fresh process (Brax's
trainers pmap, replicate and jit process-wide; the test suite's process stays clean) and print a
JSON line of what the test checks. Usage: python -m tests._brax_train ppo|sac"""

import json
import sys

from salamander_mjx.runtime import setup_jax

setup_jax()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from brax import envs  # noqa: E402

import salamander_mjx as sm  # noqa: E402
from tests.conftest import SMALL  # noqa: E402


def main(agent: str) -> dict:
    cfg = sm.load_config("default", SMALL)
    common = dict(num_timesteps=64, episode_length=8, num_envs=4, num_evals=1, num_eval_envs=4, seed=0)
    if agent == "ppo":  # the registered env, as a Brax user finds it
        from brax.training.agents.ppo import train as ppo

        make_policy, params, metrics = ppo.train(
            environment=envs.get_environment("salamander", config=cfg),
            batch_size=4,
            num_minibatches=1,
            unroll_length=4,
            num_updates_per_batch=1,
            **common,
        )
    elif agent == "sac":  # the env as sm.make_env builds it
        from brax.training.agents.sac import train as sac

        make_policy, params, metrics = sac.train(
            environment=sm.make_env(cfg),
            batch_size=8,
            min_replay_size=16,
            max_replay_size=256,
            grad_updates_per_step=1,
            **common,
        )
    else:
        raise SystemExit(f"agent is {agent!r}; expected ppo or sac")
    act, _ = make_policy(params, deterministic=True)(jnp.zeros((1, sm.env.OBS_SIZE)), jax.random.PRNGKey(0))
    return {
        "eval_reward": float(metrics["eval/episode_reward"]),
        "params_finite": all(bool(np.all(np.isfinite(np.asarray(x)))) for x in jax.tree.leaves(params)),
        "action_shape": list(act.shape),
        "action_max_abs": float(np.abs(np.asarray(act)).max()),
    }


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1])))
