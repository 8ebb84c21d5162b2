"""MJX against C MuJoCo: one step from states sampled along a C trajectory, on ground and in mud.

Both simulators get the same position-dependent contact properties (friction, the mud's negative
margin) and mud forces (computed by salamander_mjx.terrain from the C state). Both solvers run
converged (iterations 50) so that the comparison tests the model, not two different partial solves.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import salamander_mjx as sm
from salamander_mjx import robot, terrain

_QPOS_TOL = 2e-4  # [m, rad] one 5 ms step, float32 MJX vs float64 C
_QVEL_TOL = 2e-2  # [m/s, rad/s]


@pytest.fixture(scope="module")
def step():
    return jax.jit(mjx.step)


def _setup(limits: str):
    """The default config at converged solves; limits "raised": torque limits of 100 N m, so that
    servos rarely saturate (needed only under implicitfast, see `_saturated`); "default": the
    config's limits on course v2's sticky clay (`configs/mud_v2.yaml`), where the limb servos sit at
    their limit much of the time in mud (in course v3's mud they rarely reach it)."""
    over = ["sim.backend=mjx", "sim.iterations=50", "sim.ls_iterations=50"]
    if limits == "raised":
        over += ["robot.limb_torque=100", "robot.body_torque=100"]
    cfg = sm.load_config("default" if limits == "raised" else "mud_v2", over)
    return cfg, sm.make_env(cfg)


def _terrain_model(env, tp, m, d):
    """Apply the terrain's contact friction and margin of pose `d` to C model `m`."""
    idx = env.idx
    fr, margin = terrain.contact_properties(tp, jnp.asarray(d.geom_xpos[idx.contact_geoms, 1]))
    m.geom_friction[idx.contact_geoms] = np.asarray(fr)
    m.geom_margin[idx.contact_geoms] = np.asarray(margin)


def _mud_forces(env, tp, m, d):
    """The env's mud forces for C state `d` (its kinematics and mass matrix, as MJX data)."""
    mujoco.mj_forward(m, d)
    return np.asarray(env.mud_forces(tp, mjx.put_data(m, d)), np.float64)


def _saturated(m, d) -> bool:
    """Whether a servo is at its torque limit. Under implicitfast, C MuJoCo drops the kv term of a
    clamped actuator from the implicit damping and MJX 3.17 does not: one-step qvel then differs
    by up to ~0.1 rad/s on that joint (measured). Under Euler (the default) kv is explicit in both,
    and saturated states are compared too."""
    mujoco.mj_forward(m, d)
    return bool(np.any(np.abs(d.actuator_force) >= m.actuator_forcerange[:, 1] - 1e-9))


@pytest.mark.parametrize("surface, limits", [("ground", "raised"), ("mud", "raised"), ("mud", "default")])
def test_one_step_matches_c(step, surface, limits):
    cfg, env = _setup(limits)
    assert cfg.sim.integrator == "euler" or limits == "raised"
    start = 100.0 if surface == "ground" else -100.0
    tp = jax.tree.map(
        lambda x: x[0], terrain.TerrainParams.from_config(cfg.terrain).batched(1, mud_start=start)
    )
    m = robot.build_model(cfg)  # a private copy: this test edits its terrain fields
    d = mujoco.MjData(m)
    t, sp = sm.cpg.simulate(sm.cpg.PAPER_GROUND, 2.5, cfg.sim.sim_dt, cfg.cpg)
    mujoco.mj_forward(m, d)
    worst_q, worst_v, n_checked, n_saturated = 0.0, 0.0, 0, 0
    for k in range(len(t) - 1):
        q = d.qpos[env.idx.limb_qpos]
        lag = np.asarray(sm.env.limb_lag(jnp.asarray(np.mod(sp[k + 1, 6:], 2 * np.pi)), jnp.asarray(q)))
        d.ctrl[:] = np.concatenate([sp[k + 1, :6], q + np.maximum(lag, 0.0)])
        _terrain_model(env, tp, m, d)
        d.qfrc_applied[:] = _mud_forces(env, tp, m, d)
        saturated = k % 25 == 0 and _saturated(m, d)
        n_saturated += saturated
        if k % 25 == 0 and k > 0 and (limits == "default" or not saturated):
            mx = mjx.put_model(m)
            dx = mjx.make_data(mx).replace(
                qpos=jnp.asarray(d.qpos, jnp.float32),
                qvel=jnp.asarray(d.qvel, jnp.float32),
                ctrl=jnp.asarray(d.ctrl, jnp.float32),
                qfrc_applied=jnp.asarray(d.qfrc_applied, jnp.float32),
                qacc_warmstart=jnp.asarray(d.qacc_warmstart, jnp.float32),
            )
            out = step(mx, dx)
            mujoco.mj_step(m, d)
            worst_q = max(worst_q, float(np.max(np.abs(np.asarray(out.qpos) - d.qpos))))
            worst_v = max(worst_v, float(np.max(np.abs(np.asarray(out.qvel) - d.qvel))))
            n_checked += 1
        else:
            mujoco.mj_step(m, d)
    assert n_checked >= 12, n_checked
    if limits == "default":
        assert n_saturated >= 3, n_saturated  # the premise: states at the torque limit were compared
    assert np.all(np.isfinite(d.qpos))
    assert worst_q < _QPOS_TOL, (surface, worst_q, worst_v)
    assert worst_v < _QVEL_TOL, (surface, worst_q, worst_v)
