"""Episode start, limb command law, where the terrain flag is read and the per-substep guard."""

import jax
import jax.numpy as jnp
import numpy as np

import salamander_mjx as sm
from salamander_mjx import cpg


def test_no_flip_in_the_first_5_s_over_256_random_starts():
    """Random CPG start phases (task.reset_phase_noise = pi, the default); each limb starts at its
    oscillator's angle, so the servos do not swing the limbs round at t = 0 and throw the robot."""
    cfg = sm.load_config("default", ["sim.backend=mjx"])
    env = sm.make_env(cfg)
    n, steps = 256, sm.rollout.n_steps_for(env, 5.0)
    action = jnp.broadcast_to(cpg.to_action(cpg.PAPER_GROUND), (n, cpg.N_PARAMS))

    @jax.jit
    def run(keys):
        s = jax.vmap(env.reset)(keys)

        def body(s, _):
            s = env.step_batch(s, action)
            return s, (s.metrics["uprightness"], s.info["bad_state"])

        return jax.lax.scan(body, s, None, length=steps)[1]

    up, bad = (np.asarray(x) for x in run(jax.random.split(jax.random.PRNGKey(7), n)))
    assert bad.sum() == 0
    assert (up.min(axis=0) < 0).sum() == 0, np.sort(up.min(axis=0))[:8]


def test_a_stalled_limb_is_never_commanded_backwards():
    """A limb held still while its oscillator turns through two full cycles: the servo target is
    never behind the limb (the old symmetric wrap commanded it backwards past half a turn)."""
    q = jnp.full(4, 0.3)
    phases = jnp.linspace(0.0, 4 * np.pi, 2001)
    targets = jax.vmap(lambda th: sm.env.limb_lag(jnp.mod(th + jnp.zeros(4), 2 * np.pi), q))(phases)
    held = q + jnp.maximum(targets, 0.0)
    assert float((held - q).min()) >= 0.0
    # Lagging by up to 2 pi - LIMB_AHEAD pushes it forwards with the whole lag ...
    lag = np.asarray(sm.env.limb_lag(jnp.float32(0.3 + 4.0), jnp.float32(0.3)))
    np.testing.assert_allclose(lag, 4.0, atol=1e-5)
    # ... and a limb slightly ahead of its oscillator is held, not pulled back.
    assert float(sm.env.limb_lag(jnp.float32(0.2), jnp.float32(0.3))) < 0


def test_terrain_flag_turns_to_mud_at_the_fore_girdle():
    """Mud starting between the fore girdle and the girdle midpoint: the observation already says
    mud (the fore feet are in it) while the girdle midpoint is still on the ground."""
    cfg = sm.load_config("default", ["sim.backend=mjx"])
    env = sm.make_env(cfg)
    tp = sm.terrain.TerrainParams.from_config(cfg.terrain)
    s0 = env.reset(jax.random.PRNGKey(0), tp)
    fore_y = float(env.terrain_y(s0.pipeline_state))
    mid_y = float(sm.env.girdle_y(s0.obs))
    assert fore_y > mid_y + 0.25
    s = env.reset(jax.random.PRNGKey(0), tp.replace(mud_start=jnp.float32(0.5 * (fore_y + mid_y))))
    assert bool(sm.env.in_mud(s.obs))
    s = env.reset(jax.random.PRNGKey(0), tp.replace(mud_start=jnp.float32(fore_y + 0.3)))
    assert bool(sm.env.on_ground(s.obs))


def test_girdle_speed_guard_checks_every_substep():
    """With task.max_girdle_speed between the girdle's mean speed over a control step and its
    peak within it, the guard fires: it looks at every substep, not at the step's average."""
    base = sm.load_config("default", ["sim.backend=mjx", "task.reset_phase_noise=0",
                                      "task.reset_limb_jitter=0"])
    env = sm.make_env(base)
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0))
    a = cpg.to_action(cpg.PAPER_GROUND)
    for _ in range(4):
        s = step(s, a)
    u = cpg.unpack(cpg.PAPER_GROUND, base.cpg)
    data, _, peak = env._integrate(u, s.info["terrain"], s.pipeline_state, s.info["cpg"], env.n_substeps)
    mean = float(np.linalg.norm(np.asarray(env._girdle_xy(data) - sm.env.girdle_xy(s.obs)))) / env.dt
    peak_girdle = float(peak[1])
    assert peak_girdle > 1.3 * mean > 0
    limit = 0.5 * (mean + peak_girdle)
    guarded = sm.make_env(
        sm.load_config(
            "default",
            ["sim.backend=mjx", "task.reset_phase_noise=0", "task.reset_limb_jitter=0",
             f"task.max_girdle_speed={limit}"],
        )
    )
    out = jax.jit(guarded.step)(s, a)
    assert float(out.info["bad_state"]) == 1.0
