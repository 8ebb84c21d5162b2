"""The env batch sharded over several CPU devices gives the same per-env results as one device."""

import subprocess
import sys
import textwrap


SCRIPT = textwrap.dedent("""
    import os
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax, jax.numpy as jnp, numpy as np
    import salamander_mjx as sm
    from salamander_mjx import parallel
    from salamander_mjx.runtime import setup_jax
    setup_jax()  # the suite's compilation cache (SALAMANDER_JAX_CACHE) and compile census
    assert jax.device_count() == 2
    # One deterministic start on firm ground, a mud friction per env (data, as in a sweep).
    cfg = sm.load_config(
        "default",
        ["sim.backend=mjx", "sim.ctrl_dt=0.02", "task.reset_phase_noise=0", "task.reset_limb_jitter=0"],
    )
    env = sm.make_env(cfg)
    n = 4
    tp = sm.terrain.TerrainParams.from_config(cfg.terrain).batched(n, mud_friction=np.linspace(0.1, 1.0, n),
                                                                      mud_start=np.full(n, 5.0))
    s0 = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n), tp)
    a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (n, 26))
    def rollout(s, a):
        return jax.lax.scan(lambda s, _: (jax.vmap(env.step)(s, a), None), s, None, length=10)[0]

    run = jax.jit(rollout)
    s_sh, a_sh = parallel.shard_envs((s0, a))
    assert len(s_sh.obs.sharding.device_set) == 2
    many = run(s_sh, a_sh)
    # Each device steps its own 2 envs: the same program as 2 envs on one device, so the same bits.
    # (A batch of 4 on one device is another program whose float32 rounding differs; 10 steps of
    # this chaotic gait grow that to ~5e-2 in a velocity: measured, not a sharding error.)
    halves = [run(*jax.tree.map(lambda x: x[i : i + 2], (s0, a))) for i in (0, 2)]
    for x, y0, y1 in zip(jax.tree.leaves(many), *(jax.tree.leaves(h) for h in halves)):
        np.testing.assert_array_equal(np.asarray(x), np.concatenate([np.asarray(y0), np.asarray(y1)]))
    try:
        parallel.shard_envs(jnp.zeros((3, 2)))
        raise SystemExit("indivisible batch was accepted")
    except ValueError as e:
        assert "num_envs=3" in str(e) and "2" in str(e)
    # The trainer shards its env batch over as many devices as divide it (`--config paper`: 1 env).
    assert [len(parallel.env_devices(k)) for k in (1, 3, 4, 512)] == [1, 1, 2, 2]
    # open_loop pads an odd batch to the device count and returns exactly the requested envs.
    r = sm.open_loop(cfg, sm.cpg.PAPER_GROUND, 0.2, mud_friction=np.array([0.2, 0.4, 0.6]))
    assert r["xy"].shape[0] == 3
    print("OK")
""")


def test_sharded_matches_single_device():
    """4 envs sharded over 2 CPU devices give bitwise the results of each device's 2 envs stepped
    on one device (per-env terrain, 10 control steps); an indivisible batch is refused; open_loop
    pads an odd batch and returns exactly its envs."""
    p = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "OK" in p.stdout
