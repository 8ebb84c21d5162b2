"""The servo audit (analysis.servo_load) reports torque saturation against the config's limits,
and samples only steps in mud."""

import jax
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import analysis, cpg, policy


@pytest.fixture(scope="module")
def weak_limbs():
    # 0.1 s steps, 3 s rollouts; limb servos far too weak for their setpoints: they sit at the limit.
    # The default's reset noise (not SMALL's one deterministic start): 4 starts that differ, so the
    # figures below are a spread over starts, not one chaotic trajectory.
    cfg = sm.load_config("default", ["sim.backend=mjx", "sim.ctrl_dt=0.1", "robot.limb_torque=0.05"])
    gaits = [policy.fixed(cpg.PAPER_GROUND), policy.fixed(policy.with_drive(cpg.PAPER_GROUND, 2.0))]
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    return cfg, gaits, keys


def test_weak_limb_servos_are_at_their_limit_and_body_servos_are_not(weak_limbs):
    cfg, gaits, keys = weak_limbs
    r = analysis.servo_load(cfg, gaits, 3.0, settle_s=1.0, keys=keys, mud_start=-1e3, mud_end=1e3)
    assert r["limb_saturated"].shape == (2, 4)
    np.testing.assert_allclose(r["mud_time"], 2.0)  # steps 10..29 of 0.1 s, all in mud
    # At 0.05 N m the limb servo is at its limit except near the zero crossings of its tracking error
    # and where the limb runs ahead of its phase (its target then holds it: env.servo_targets_from).
    # Measured over 16 such starts (3 s): PAPER_GROUND 0.79-0.88 of the samples (mean 0.83), drive 2.0
    # 0.71-0.81 (mean 0.76); one start is 20 samples x 4 limbs, and which of them run ahead moves with
    # float rounding (one start read 0.86-0.88 on one machine, 0.78 on another). A limit read from
    # anywhere but the config (the default's 6 N m) gives ~0 here.
    assert (r["limb_saturated"].mean(axis=1) > 0.7).all(), r["limb_saturated"]
    assert (r["limb_saturated"] > 0.6).all(), r["limb_saturated"]
    assert (r["body_saturated"] < 0.5).all(), r["body_saturated"]
    assert (r["limb_torque"] <= 0.05 + 1e-6).all() and (r["limb_torque"] > 0.04).all()
    assert np.isfinite(r["mud_speed"]).all() and np.isfinite(r["root_height"]).all()


def test_no_mud_no_samples(weak_limbs):
    cfg, gaits, keys = weak_limbs
    r = analysis.servo_load(cfg, gaits, 3.0, settle_s=1.0, keys=keys, mud_start=1e3, mud_end=2e3)
    assert (r["mud_time"] == 0).all()
    assert np.isnan(r["mud_speed"]).all() and np.isnan(r["limb_saturated"]).all()


def test_settle_beyond_the_rollout_is_refused(weak_limbs):
    cfg, gaits, _ = weak_limbs
    with pytest.raises(ValueError, match="settle_s=5"):
        analysis.servo_load(cfg, gaits, 3.0, settle_s=5.0)
