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


def test_critic_probes_record_q_and_the_discounted_return_collected_after_it():
    """The critic check's data (`stats["probe_q"]`, `["probe_return"]` where `["probe_end"]`): with
    a frozen critic that outputs the constant c, a probe records c where it starts and closes with
    sum_k gamma^k r_k over its steps plus gamma^k c, the bootstrap where the time limit cut it off
    (as in the TD target). gamma 0.7: probes of ceil(3 / 0.3) = 10 steps, the smoke's episode
    length; gamma 0.5: 6 steps, so the episode's 10 steps hold a probe of 6 and one of 4 (closed
    by the episode's end). Probes started before the critic's first update are not reported."""
    import jax
    import jax.numpy as jnp

    import salamander_mjx as sm
    from salamander_mjx.learners.ddpg import train as T

    c = 0.7
    for gamma, lengths in ((0.7, (10,)), (0.5, (6, 4))):
        assert T.probe_length(gamma) == lengths[0]
        cfg = sm.load_config("smoke", ["train.num_envs=8", "ddpg.updates_per_step=0", f"ddpg.gamma={gamma}"])
        fns = T.make_train(cfg, sm.make_env(cfg))
        ts = jax.jit(fns.init)(jax.random.PRNGKey(5), None)
        critic = jax.tree.map(jnp.zeros_like, ts.ddpg.critic)
        critic[-1]["b"] = critic[-1]["b"] + c
        # as if the critic had been trained: probes report only a critic that had updates
        ts = ts._replace(ddpg=ts.ddpg._replace(critic=critic), updates=jnp.int32(1))
        f = jax.jit(fns.chunk)
        stats = []
        for _ in range(3):  # 12 steps: every env finishes its first 10-step episode
            ts, s = f(ts)
            stats.append(jax.tree.map(np.asarray, s))
        cat = {k: np.concatenate([s[k] for s in stats]) for k in ("done", "reward", "probe_end", "probe_q",
                                                                  "probe_return")}
        assert cat["done"][9].all() and not cat["done"][:9].any()
        t0 = 0
        for n in lengths:  # each probe closes at its last step with its own rewards + the tail
            end = t0 + n - 1
            assert cat["probe_end"][end].all() and not cat["probe_end"][t0:end].any()
            expect = (gamma ** np.arange(n)[:, None] * cat["reward"][t0 : end + 1]).sum(0) + gamma**n * c
            np.testing.assert_allclose(cat["probe_return"][end], expect, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(cat["probe_q"][end], c, rtol=1e-6)
            t0 = end + 1
    ts0 = jax.jit(fns.init)(jax.random.PRNGKey(5), None)  # updates 0: the first probes are not reported
    ends = []
    for _ in range(2):  # 8 steps: the 6-step probes close
        ts0, s0 = f(ts0)
        ends.append(np.asarray(s0["probe_end"]))
    assert not np.concatenate(ends).any()
    # trained from step 8 on: the probe that started untrained at step 6 and closes at step 9 is
    # not reported; the one from step 10 closes at step 15, reported
    ts0, s0 = f(ts0._replace(updates=jnp.int32(1)))
    assert not np.asarray(s0["probe_end"]).any()
    ts0, s0 = f(ts0)
    assert np.asarray(s0["probe_end"])[3].all() and not np.asarray(s0["probe_end"])[:3].any()
