"""n-step window (salamander_mjx/ddpg/nstep.py) against a plain-Python model of per-env episodes."""

import jax.numpy as jnp
import numpy as np
import pytest

from salamander_mjx.ddpg import nstep, replay


def _model(rewards, dones, terms, n, gamma):
    """For each start t (with t + n - 1 < T): (R, index of the bootstrap step, terminated, horizon)
    of one env, walking the episode forward from t until its end or n steps."""
    out = []
    for t in range(len(rewards) - n + 1):
        ret, k = 0.0, 0
        while True:
            ret += gamma ** k * rewards[t + k]
            if dones[t + k] or k == n - 1:
                break
            k += 1
        out.append((ret, t + k, terms[t + k], k + 1))
    return out


@pytest.mark.parametrize("n", [1, 3, 5])
def test_window_matches_python_model(n):
    rng = np.random.default_rng(n)
    T, N, gamma = 23, 4, 0.9
    rewards = rng.normal(size=(T, N)).astype(np.float32)
    dones = rng.random((T, N)) < 0.2
    terms = dones & (rng.random((T, N)) < 0.5)  # the rest of the ends are time limits
    obs = rng.normal(size=(T, N, 7)).astype(np.float32)
    nxt = rng.normal(size=(T, N, 7)).astype(np.float32)
    w = nstep.window_init(n, N, 7, 26)
    got = []
    for t in range(T):
        tr = replay.Transition(jnp.asarray(obs[t]), jnp.full((N, 26), float(t)), jnp.asarray(rewards[t]),
                               jnp.asarray(nxt[t]), jnp.asarray(terms[t], jnp.float32), jnp.ones(N))
        w = nstep.window_push(w, tr, jnp.asarray(dones[t], jnp.float32), jnp.ones(N, bool))
        out, ok = nstep.window_transition(w, gamma)
        assert bool(np.all(np.asarray(ok))) == (t >= n - 1)
        if t >= n - 1:
            got.append(out)
    for e in range(N):
        want = _model(rewards[:, e], dones[:, e], terms[:, e], n, gamma)
        assert len(want) == len(got)
        for t, (g, (ret, k, term, h)) in enumerate(zip(got, want)):
            np.testing.assert_allclose(float(g.reward[e]), ret, rtol=1e-5, atol=1e-6)
            np.testing.assert_array_equal(np.asarray(g.obs[e]), obs[t, e])
            assert float(g.action[e, 0]) == t  # the action of the window's first step
            np.testing.assert_array_equal(np.asarray(g.next_obs[e]), nxt[k, e])
            assert float(g.terminated[e]) == float(term) and float(g.horizon[e]) == h


def test_window_n1_is_the_one_step_transition():
    w = nstep.window_init(1, 2, 7, 26)
    tr = replay.Transition(jnp.ones((2, 7)), jnp.zeros((2, 26)), jnp.array([0.3, -0.7]), 2 * jnp.ones((2, 7)),
                           jnp.array([0.0, 1.0]), jnp.ones(2))
    out, ok = nstep.window_transition(nstep.window_push(w, tr, jnp.array([0.0, 1.0]), jnp.ones(2, bool)), 0.9)
    assert np.all(np.asarray(ok))
    for a, b in zip(out, tr):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_invalid_step_invalidates_only_the_transitions_that_sum_it():
    n, N = 3, 1
    w = nstep.window_init(n, N, 7, 26)
    oks = []
    for t in range(6):
        tr = replay.Transition(jnp.zeros((N, 7)), jnp.zeros((N, 26)), jnp.ones(N), jnp.zeros((N, 7)), jnp.zeros(N),
                               jnp.ones(N))
        w = nstep.window_push(w, tr, jnp.zeros(N), jnp.array([t != 3]))
        oks.append(bool(nstep.window_transition(w, 0.9)[1][0]))
    # windows [0-2] ok, [1-3] [2-4] [3-5] contain the bad step 3
    assert oks == [False, False, True, False, False, False]


def test_window_rejects_bad_n():
    with pytest.raises(ValueError, match="n_step=0"):
        nstep.window_init(0, 2, 7, 26)
