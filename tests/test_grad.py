"""jax.grad through the whole env step (CPG, servos, contacts, mud) over a short rollout."""

import jax
import jax.numpy as jnp
import numpy as np

import salamander_mjx as sm


def test_grad_of_progress_wrt_cpg_params_and_mud_friction():
    # Differentiable mode: one solver iteration (MJX's while_loop is not reverse-differentiable)
    # and pyramidal cones (the elliptic cone's norm has a NaN gradient at zero slip).
    cfg = sm.load_config(
        "default",
        [
            "sim.iterations=1",
            "sim.cone=pyramidal",
            "sim.ctrl_dt=0.01",
            "task.reset_phase_noise=0",
            "task.reset_limb_jitter=0",
        ],
    )
    env = sm.make_env(cfg)
    # Shallow mud (5 mm): the feet stand on its bottom, where the mud friction acts, within 0.1 s
    # (in the default 10 cm mud the mud's resistance still carries them then).
    base = sm.terrain.TerrainParams.from_config(cfg.terrain).replace(
        mud_start=jnp.float32(-10.0), mud_depth=jnp.float32(0.005)
    )

    def progress(params, mud_friction):
        tp = base.replace(mud_friction=mud_friction)
        s = env.reset(jax.random.PRNGKey(0), tp)
        a = sm.cpg.to_action(params)

        def body(s, _):
            return env.step(s, a), None

        s, _ = jax.lax.scan(body, s, None, length=10)  # 0.1 s in mud
        return s.info["prev_xy"][1] - env.reset(jax.random.PRNGKey(0), tp).info["prev_xy"][1]

    g_params, g_mu = jax.jit(jax.grad(progress, argnums=(0, 1)))(
        jnp.asarray(sm.cpg.PAPER_GROUND), jnp.float32(0.3)
    )
    g_params, g_mu = np.asarray(g_params), float(g_mu)
    assert np.all(np.isfinite(g_params)) and np.isfinite(g_mu)
    assert np.count_nonzero(g_params) >= 10, g_params
    assert g_mu != 0.0
