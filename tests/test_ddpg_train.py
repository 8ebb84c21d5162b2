"""The DDPG training step (ddpg.train.make_train) in this process: per-episode drive offsets of the
exploration noise. (Its own file, so that xdist runs it beside test_train_cli's command tests.)"""

import numpy as np


def test_episode_drive_offsets_are_drawn_at_start_and_redrawn_at_each_reset():
    """`ddpg.noise_episode_sd` > 0: the drive's OU state starts at mu + N(0, sd) per env (sd in drive
    units, stored normalized), the other dimensions at mu; an env whose episode ended gets a new
    offset, a running one keeps its OU path. 0 (default): every env starts at mu."""
    import jax

    import salamander_mjx as sm
    from salamander_mjx.ddpg import train as T

    drive = sm.env.ACTION_SPEC.exploration
    scale = 2.0 / (sm.env.ACTION_SPEC.high[drive] - sm.env.ACTION_SPEC.low[drive])
    over = ["train.num_envs=256", "ddpg.noise_mu=0", "ddpg.noise_beta=0", "ddpg.noise_sigma=0",
            "ddpg.noise_sigma_other=0"]
    cfg = sm.load_config("smoke", over + ["ddpg.noise_episode_sd=0.5"])
    fns = T.make_train(cfg, sm.make_env(cfg))
    ts = jax.jit(fns.init)(jax.random.PRNGKey(3), None)
    x0 = np.asarray(ts.noise)
    assert np.all(np.delete(x0, drive, axis=1) == 0.0)
    assert abs(x0[:, drive].std() / scale - 0.5) < 0.1 and abs(x0[:, drive].mean()) < 0.1 * scale
    ts1, stats = jax.jit(fns.chunk)(ts)  # 4 steps of 0.02 s: episodes of 0.2 s do not end yet
    np.testing.assert_array_equal(np.asarray(ts1.noise), x0)  # sigma 0, beta -> held offsets
    cfg0 = sm.load_config("smoke", over)
    ts0 = jax.jit(T.make_train(cfg0, sm.make_env(cfg0)).init)(jax.random.PRNGKey(3), None)
    assert np.all(np.asarray(ts0.noise) == 0.0)
    # Run until every episode of 0.2 s (10 steps) has ended once: all offsets are new draws.
    f = jax.jit(fns.chunk)
    for _ in range(2):
        ts1, stats = f(ts1)
    x3 = np.asarray(ts1.noise)[:, drive]
    assert np.all(x3 != x0[:, drive]) and abs(x3.std() / scale - 0.5) < 0.1
