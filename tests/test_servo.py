"""The servos' torque-speed envelope (`salamander_mjx/servo.py`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import servo
from salamander_mjx.config import ConfigError

KP, KV, T = 20.0, 0.3, 6.0
RATED, NO_LOAD = 8.0, 16.0


def _torque(ctrl, q, qdot):
    """The position actuator's law (MuJoCo's, before its +-T clamp)."""
    return KP * (ctrl - q) - KV * qdot


def _limit(ctrl, q, qdot):
    n = np.shape(q)
    return np.asarray(
        servo.limit_speed(
            jnp.asarray(ctrl, jnp.float32), jnp.asarray(q, jnp.float32), jnp.asarray(qdot, jnp.float32),
            jnp.full(n, KP), jnp.full(n, KV), jnp.full(n, T), RATED, NO_LOAD,
        )
    )


def test_below_the_rated_speed_targets_are_untouched_bit_for_bit():
    rng = np.random.default_rng(0)
    ctrl, q = rng.uniform(-5, 5, (2, 1000)).astype(np.float32)
    qdot = rng.uniform(-RATED, RATED, 1000).astype(np.float32)
    np.testing.assert_array_equal(_limit(ctrl, q, qdot), ctrl)


def test_the_driving_torque_falls_to_zero_at_the_no_load_speed_and_braking_keeps_the_limit():
    q = np.zeros(6, np.float32)
    qdot = np.array([12.0, -12.0, 16.0, 20.0, 12.0, -20.0], np.float32)
    # full-effort targets: the first four drive the joint the way it turns, the last two brake it
    ctrl = np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0], np.float32)
    tau = np.clip(_torque(_limit(ctrl, q, qdot), q, qdot), -T, T)
    half = T * (NO_LOAD - 12.0) / (NO_LOAD - RATED)  # 3 N m at 12 rad/s
    np.testing.assert_allclose(tau, [half, -half, 0.0, 0.0, -T, T], atol=1e-5)


def test_a_torque_inside_the_envelope_is_kept():
    q, qdot = np.zeros(2, np.float32), np.array([12.0, 20.0], np.float32)
    ctrl = np.array([(2.0 + KV * 12.0) / KP, (-1.0 + KV * 20.0) / KP], np.float32)  # 2 N m driving, 1 braking
    np.testing.assert_array_equal(_limit(ctrl, q, qdot), ctrl)


def test_no_load_speed_zero_switches_it_off():
    ctrl = jnp.ones(3)
    assert servo.limit_speed(ctrl, jnp.zeros(3), jnp.full(3, 100.0), 1.0, 1.0, 1.0, 0.0, 0.0) is ctrl


def test_a_free_limb_driven_at_full_torque_stays_below_the_no_load_speed():
    """1 s of every limb commanded 2.5 rad ahead (its full 6 N m) through the env's physics substep
    (C backend): without the envelope the limbs spin up to ~100 rad/s (measured), with it they
    settle below the no-load speed."""
    speeds = [f"robot.servo_rated_speed={RATED}", f"robot.servo_no_load_speed={NO_LOAD}"]
    cfg = sm.load_config("default", ["sim.backend=c", *speeds])
    env = sm.rollout.env_for(cfg)
    s = env.reset(jax.random.PRNGKey(0))
    tp = s.info["terrain"]

    @jax.jit
    def run(data):
        def one(d, _):
            d = env.physics_substep(tp, d, jnp.zeros(6), d.qpos[env.idx.limb_qpos] + 2.5)
            return d, d.qvel[env.idx.limb_dof]

        return jax.lax.scan(one, data, None, length=200)[1]

    speed = np.abs(np.asarray(run(s.pipeline_state)))
    assert speed[100:].mean() > 0.5 * NO_LOAD, speed[100:].mean(axis=0)  # they do spin
    assert speed.max() < NO_LOAD, speed.max(axis=0)


def test_rated_speed_must_be_below_the_no_load_speed():
    with pytest.raises(ConfigError, match=r"servo_rated_speed=16.0: must be below robot.servo_no_load_speed"):
        sm.load_config("default", ["robot.servo_rated_speed=16", "robot.servo_no_load_speed=16"])
    # No speed limit: the rated speed is unused.
    sm.load_config("default", ["robot.servo_no_load_speed=0", "robot.servo_rated_speed=16"])
