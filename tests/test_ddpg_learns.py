"""DDPG from our own parts solves a small known continuous-control problem: a 1-D point mass
driven to the origin (double integrator, quadratic cost), 64 parallel envs, well under a minute."""

import jax
import jax.numpy as jnp

from salamander_mjx.learners.ddpg import learner, networks, noise, replay

DT, N_ENVS, HORIZON = 0.1, 64, 40
HEADS = (True,)  # one tanh output head


def _step(s, a):
    x, v = s[:, 0], s[:, 1]
    v = v + DT * a[:, 0]
    x = x + DT * v
    r = -(x**2) - 0.1 * v**2 - 0.01 * a[:, 0] ** 2
    return jnp.stack([x, v], 1), r


def _eval(actor, key):
    s = jax.random.uniform(key, (256, 2), minval=-1.0, maxval=1.0) * jnp.array([1.0, 0.0])
    ret = 0.0
    for _ in range(HORIZON):
        s, r = _step(s, networks.actor_apply(actor, s, HEADS))
        ret += r
    return float(jnp.mean(ret)), float(jnp.mean(jnp.abs(s[:, 0])))


def test_ddpg_point_mass_reaches_goal():
    key = jax.random.PRNGKey(0)
    st = learner.init(key, 2, 1, hidden=(64, 64))
    hp = learner.Hyperparams(actor_lr=1e-3, critic_lr=1e-3, gamma=0.95, tau=0.01, anchor_weight=0.0)
    buf = replay.replay_init(20000, 2, 1)
    before = _eval(st.actor, jax.random.PRNGKey(1))

    @jax.jit
    def episode(st, buf, key):
        k0, key = jax.random.split(key)
        s = jax.random.uniform(k0, (N_ENVS, 2), minval=-1.0, maxval=1.0) * jnp.array([1.0, 0.0])
        x_noise = jnp.zeros((N_ENVS, 1))

        def body(carry, k):
            st, buf, s, x_noise = carry
            kn, ks = jax.random.split(k)
            x_noise = noise.ou_step(x_noise, kn, 0.0, 0.5, 0.6, DT)
            a = jnp.clip(networks.actor_apply(st.actor, s, HEADS) + x_noise, -1.0, 1.0)
            s2, r = _step(s, a)
            buf = replay.replay_add(buf, replay.Transition(s, a, r, s2, jnp.zeros(N_ENVS)))
            st, _ = learner.update(st, replay.replay_sample(buf, ks, 256), hp, HEADS)
            return (st, buf, s2, x_noise), None

        (st, buf, _, _), _ = jax.lax.scan(body, (st, buf, s, x_noise), jax.random.split(key, HORIZON))
        return st, buf

    for i in range(60):
        key, k = jax.random.split(key)
        st, buf = episode(st, buf, k)
    ret, dist = _eval(st.actor, jax.random.PRNGKey(1))
    # An untrained actor leaves the mass near its start (|x| ~ 0.5); LQR-like control brings it
    # within a few cm in 4 s.
    assert before[1] > 0.3, before
    assert dist < 0.1, (before, ret, dist)
    assert ret > before[0] / 3, (before, ret)
