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


def _numpy_cpg(params, cs, n_sub, dt, rk4, gain):
    """An independent float64 reference of the CPG over n_sub steps: eq. (6) with the dense coupling
    matrices (`cpg.coupling_matrices`, one sine per receiver-sender pair), for envs [n, ...]."""
    W, PHI = (np.stack(m) for m in zip(*(sm.cpg.coupling_matrices(p) for p in params)))
    u = [sm.cpg.unpack(p, sm.load_config("default").cpg) for p in params]
    nu, R = (np.stack([np.asarray(getattr(x, f), np.float64) for x in u]) for f in ("nu", "R"))
    rho, eps = params[:, 6:7], params[:, 0:6]

    def deriv(th, r, rd):
        coupling = np.sum(W * r[:, None, :] * np.sin(th[:, None, :] - th[:, :, None] + PHI), axis=2)
        return 2 * np.pi * nu + coupling, rd, rho * (0.25 * rho * (R - r) - rd)

    s = [np.array(x, np.float64) for x in cs]
    body, limb = [], []
    for _ in range(n_sub):
        k1 = deriv(*s)
        if rk4:
            k2 = deriv(*(x + 0.5 * dt * k for x, k in zip(s, k1)))
            k3 = deriv(*(x + 0.5 * dt * k for x, k in zip(s, k2)))
            k4 = deriv(*(x + dt * k for x, k in zip(s, k3)))
            s = [x + dt / 6 * (a + 2 * b + 2 * c + d) for x, a, b, c, d in zip(s, k1, k2, k3, k4)]
        else:
            s = [x + dt * k for x, k in zip(s, k1)]
        s[0] = s[0] % (2 * np.pi)
        x = s[1] * (1 + np.cos(s[0]))
        pair = sm.cpg.BODY_JOINT_PAIR
        body.append(eps * (x[:, pair] - x[:, pair + 8]))
        limb.append((gain * s[0][:, 16:]) % (2 * np.pi))
    return s, np.stack(body), np.stack(limb)


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_host_cpg_matches_the_jax_cpg_over_a_control_step(integrator):
    # 200 substeps of 5 ms from random oscillator states, with parameters scattered around Table 1
    # (some drives outside the saturation band, where the oscillators stop): the setpoints of every
    # substep and the final state. Tolerances: float32 (JAX) against float64 over 200 steps.
    # 200 substeps of 5 ms from random oscillator states, with parameters scattered around Table 1
    # (a quarter of the drives above the limbs' saturation, where their oscillators fall silent):
    # the setpoints of every substep and the final state. The host twin (float64) against an
    # independent float64 reference, tightly; the JAX CPG (float32) against it within float32's
    # accumulated rounding.
    cfg = sm.load_config("default", [f"cpg.integrator={integrator}"])
    env = sm.make_env(cfg)
    n, n_sub = 32, env.n_substeps
    rng = np.random.default_rng(1)
    action = np.clip(np.asarray(sm.cpg.to_action(sm.cpg.PAPER_GROUND)) + rng.normal(0, 0.3, (n, 26)), -1, 1)
    params = np.asarray(jax.vmap(sm.cpg.from_action)(jnp.asarray(action)), np.float64)
    params[: n // 4, 7] = 4.0
    u = jax.vmap(lambda p: sm.cpg.unpack(p, cfg.cpg))(jnp.asarray(params, jnp.float32))
    cs = sm.cpg.CPGState(*(jnp.asarray(x, jnp.float32) for x in (
        rng.uniform(0, 2 * np.pi, (n, 20)), rng.uniform(0, 0.5, (n, 20)), rng.normal(0, 1, (n, 20)))))
    rk4 = integrator == "rk4"
    ref_s, ref_body, ref_limb = _numpy_cpg(np.asarray(params, np.float32), cs, n_sub, cfg.sim.sim_dt, rk4,
                                           cfg.cpg.limb_gain)
    f64 = lambda x: np.array(x, np.float64)  # noqa: E731
    phase, amplitude, rate = (f64(x) for x in cs)
    body, limb = np.empty((n_sub, n, 6)), np.empty((n_sub, n, 4))
    hostlaws.cpg_substeps(f64(u.nu), f64(u.R), f64(u.rho), f64(u.eps), f64(u.w_in), f64(u.phi_in), phase,
                          amplitude, rate, cfg.sim.sim_dt, rk4, cfg.cpg.limb_gain, body, limb)
    wrapped = lambda a, b: np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)  # noqa: E731
    np.testing.assert_allclose(body, ref_body, atol=1e-9)
    assert wrapped(limb, ref_limb).max() < 1e-9 and wrapped(phase, ref_s[0]).max() < 1e-9
    np.testing.assert_allclose(amplitude, ref_s[1], atol=1e-9)
    np.testing.assert_allclose(rate, ref_s[2], atol=1e-9)
    env_last = lambda t: jax.tree.map(lambda x: jnp.moveaxis(x, 0, -1), t)  # noqa: E731
    jax_cpg = jax.jit(lambda u, c: env._cpg_substeps(env_last(u), env_last(c), n_sub))
    jax_cs, (jax_body, _) = jax_cpg(u, cs)
    np.testing.assert_allclose(np.moveaxis(np.asarray(jax_body), -1, 1), ref_body, atol=1e-3)
    assert wrapped(np.asarray(jax_cs.phase).T, ref_s[0]).max() < 1e-3
    # The premises: the oscillators moved and coupled, and the silent limbs were exercised.
    assert np.abs(body).max() > 0.3 and np.ptp(limb) > 6.0
    nu = np.asarray(u.nu)
    assert (nu[: n // 4, 16:] < 1e-6).all() and (nu[n // 4:, 16:] > 0.1).any()
    free = (np.asarray(cs.phase) + 2 * np.pi * nu * n_sub * cfg.sim.sim_dt) % (2 * np.pi)
    assert wrapped(phase, free).max() > 0.1  # the coupling moved the phases off free running
