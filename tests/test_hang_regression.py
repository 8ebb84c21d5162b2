"""Regression test for the XLA:CPU deadlock seen with jax 0.10.2 (shared/design/hazards.md):
the pinned JAX must finish a jitted 200-step scan of batched env steps at 256 envs."""

import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import jax, jax.numpy as jnp, numpy as np
    import salamander_mjx as sm
    cfg = sm.load_config("default", ["sim.backend=mjx", "sim.ctrl_dt=0.005"])  # one mjx.step per env step
    env = sm.make_env(cfg)
    n = 256
    s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))
    a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (n, 26))
    def run(s):
        return jax.lax.scan(lambda s, _: (jax.vmap(env.step)(s, a), None), s, None, length=200)[0]
    out = jax.jit(run)(s)
    y = np.asarray(sm.env.girdle_y(out.obs))
    assert np.all(np.isfinite(y)), "non-finite observation"
    print("OK", jax.__version__, float(y.mean()))
""")


@pytest.mark.slow
def test_pinned_jax_completes_200_step_scan_at_256_envs(tmp_path):
    """Slow (its own 256-env program in a fresh process); the default run steps 256 envs in a jitted
    scan of batched env steps too (test_start.py::test_no_flip_in_the_first_5_s_over_256_random_starts),
    and CI runs this one at every landing (`pytest -m slow`)."""
    try:
        p = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=480)
    except subprocess.TimeoutExpired:
        pytest.fail("200-step scan of 256 batched env steps did not finish in 480 s (XLA:CPU hang?)")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "OK" in p.stdout
