"""The C backend's host laws (`hostlaws`, Numba, float64) against the JAX laws the MJX backend runs.

States come from an MJX walk into course v3's yielding mud (so the mud forces, the feet's mud
state, the contact margins and the servo envelope are all exercised); each law is evaluated on
the same state by both implementations.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import hostlaws, terrain
from salamander_mjx import constants as C


@pytest.fixture(scope="module")
def walk():
    """(mjx env, c env, states along a 1.2 s walk whose fore half enters the mud [k][n], setpoints)."""
    over = ["sim.ctrl_dt=0.1", "task.episode_length_s=5", "terrain.mud_start=0.25"]
    env = sm.make_env(sm.load_config("smoke", over))
    cenv = sm.make_env(sm.load_config("smoke", over + ["sim.backend=c"]))
    n = 8
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(4), n))
    a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (n, 26))
    step = jax.jit(env.step_batch)
    states = []
    for k in range(12):
        s = step(s, a)
        if k % 3 == 2:
            states.append(s)
    return env, cenv, states


def _jax_laws(env, tp, data, body, limb):
    ctrl = env.limit_servo_speed(env.servo_targets_from(body, limb, data.qpos), data)
    mud = terrain.mud_state(tp, data, env.idx, env.cfg.sim.sim_dt, C.FOOT_RADIUS)
    qfrc = env.mud_forces(tp, data)
    g = env.idx.contact_geoms
    depth = terrain.contact_depths(tp, env.idx, mud)
    friction, margin = terrain.contact_properties(tp, data.geom_xpos[g, 1], depth)
    peak = env._peak(data, jnp.zeros(2, jnp.float32))
    return dict(ctrl=ctrl, mud=mud, qfrc=qfrc, friction=friction, margin=margin, peak=peak)


def test_host_laws_match_the_jax_laws_on_states_in_the_mud(walk):
    from mujoco import mjx

    env, cenv, states = walk
    jax_laws = jax.jit(jax.vmap(lambda tp, d, body, limb: _jax_laws(env, tp, d, body, limb)))
    full_m = jax.jit(jax.vmap(lambda d: mjx.full_m(env.mjx_model, d)))
    rng = np.random.default_rng(0)
    seen = dict(qfrc=0.0, mud=0.0, bind=0, margin=0.0)
    for s in states:
        d = s.pipeline_state
        n = d.qpos.shape[0]
        # Joint speeds up to the servos' no-load speed (a walk stays below the rated 8 rad/s, where
        # the envelope is the plain torque clamp): the envelope's speed-dependent cap binds.
        dof = env.idx.joint_dof
        w0 = env.cfg.robot.servo_no_load_speed
        fast = rng.uniform(-w0, w0, (n, len(dof)))
        d = d.replace(qvel=d.qvel.at[:, dof].set(jnp.asarray(fast, jnp.float32)))
        tp = s.info["terrain"]
        # Setpoints far from the pose (up to 1.5 rad) so that the torque-speed envelope binds somewhere.
        body = jnp.asarray(rng.uniform(-1.5, 1.5, (n, 6)), jnp.float32)
        limb = jnp.asarray(rng.uniform(0.0, 2 * np.pi, (n, 4)), jnp.float32)
        ref = {k: np.asarray(v, np.float64) for k, v in jax_laws(tp, d, body, limb).items()}
        tp_values = np.stack([np.asarray(getattr(tp, f)) for f in terrain.FIELDS], axis=-1)
        fields = {f: np.asarray(getattr(d, f)) for f in ("geom_xpos", "geom_xmat", "subtree_com", "cdof")}
        fields["M"] = np.asarray(full_m(d))
        host = cenv.c_physics.substep_laws(tp_values, d.qpos, d.qvel, fields, d.userdata, body, limb)
        np.testing.assert_allclose(host["ctrl"], ref["ctrl"], atol=2e-5)
        np.testing.assert_allclose(host["mud"], ref["mud"], atol=2e-5)
        np.testing.assert_allclose(host["friction"], ref["friction"], atol=1e-6)
        np.testing.assert_allclose(host["margin"], ref["margin"], atol=2e-6)
        # float32 Cholesky of M + h C against float64: relative to the largest force in the batch.
        scale = np.abs(ref["qfrc"]).max()
        np.testing.assert_allclose(host["qfrc"], ref["qfrc"], atol=2e-4 * scale + 1e-6)
        peak = np.zeros((n, 2))
        cp = cenv.c_physics
        hostlaws.update_peak(np.asarray(d.qvel, np.float64), np.asarray(d.cvel, np.float64),
                                np.asarray(d.subtree_com, np.float64), np.asarray(d.xipos, np.float64),
                                cp.robot.girdle_bodies, cp.robot.root_body, peak)
        np.testing.assert_allclose(peak, ref["peak"], rtol=1e-5)
        free = env.servo_targets_from
        unlimited = np.asarray(jax.vmap(free)(body, limb, d.qpos))
        seen["bind"] += int(np.sum(np.abs(unlimited - ref["ctrl"]) > 1e-3))
        seen["qfrc"] = max(seen["qfrc"], scale)
        seen["mud"] = max(seen["mud"], float(np.abs(ref["mud"]).max()))
        seen["margin"] = max(seen["margin"], float(-ref["margin"].min()))
    # The premises: every law was exercised away from its trivial value.
    assert seen["qfrc"] > 1.0 and seen["mud"] > 1e-3 and seen["margin"] > 1e-3 and seen["bind"] > 0, seen
