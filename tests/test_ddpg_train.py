"""The DDPG training step (ddpg.train.make_train) in this process: per-episode drive offsets of the
exploration noise. (Its own file, so that xdist runs it beside test_train_cli's command tests.)"""

import numpy as np


def test_episode_drive_offsets_are_drawn_at_start_and_redrawn_at_each_reset():
    """`ddpg.noise_episode_sd` > 0: the drive's OU state starts at mu + N(0, sd) per env (sd in drive
    units, stored normalized), the other dimensions at mu; an env whose episode ended gets a new
    offset, a running one keeps its OU path. 0 (default): every env starts at mu."""
    import jax

    import salamander_mjx as sm
    from salamander_mjx.learners.ddpg import train as T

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


def test_episode_start_q_and_discounted_return_are_what_the_episode_collected():
    """The critic-error check's data (`stats["q_start"]`, `stats["discounted_return"]` at each
    finished episode): with a frozen critic that outputs the constant c (no updates), Q at the
    episode's first step is c and its discounted return is sum_k gamma^k r_k over its 10 steps of
    0.02 s plus gamma^10 c, the bootstrap where the time limit cut it off (as in the TD target)."""
    import jax
    import jax.numpy as jnp

    import salamander_mjx as sm
    from salamander_mjx.learners.ddpg import train as T

    cfg = sm.load_config("smoke", ["train.num_envs=8", "ddpg.updates_per_step=0"])
    fns = T.make_train(cfg, sm.make_env(cfg))
    ts = jax.jit(fns.init)(jax.random.PRNGKey(5), None)
    c = 0.7
    critic = jax.tree.map(jnp.zeros_like, ts.ddpg.critic)
    critic[-1]["b"] = critic[-1]["b"] + c
    ts = ts._replace(ddpg=ts.ddpg._replace(critic=critic))
    f = jax.jit(fns.chunk)
    stats = []
    for _ in range(3):  # 12 steps: every env finishes its first 10-step episode
        ts, s = f(ts)
        stats.append(jax.tree.map(np.asarray, s))
    keys = ("done", "reward", "q_start", "discounted_return")
    cat = {k: np.concatenate([s[k] for s in stats]) for k in keys}
    gamma = cfg.ddpg.gamma
    assert cat["done"][9].all() and not cat["done"][:9].any()
    expect = (gamma ** np.arange(10)[:, None] * cat["reward"][:10]).sum(0) + gamma**10 * c
    np.testing.assert_allclose(cat["discounted_return"][9], expect, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(cat["q_start"][9], c, rtol=1e-6)
    # the next episode starts afresh: after 2 of its steps, its return is its own 2 rewards + tail
    expect2 = cat["reward"][10] + gamma * cat["reward"][11] + gamma**2 * c
    np.testing.assert_allclose(cat["discounted_return"][11], expect2, rtol=1e-5, atol=1e-6)
