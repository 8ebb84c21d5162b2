"""DDPG training of thousands of salamanders: pre-training and jitted collect-and-update chunks.

`make_train(cfg, env)` returns pure, jittable functions (PureJaxRL / Brax style):
  init(key, actor) -> TrainState          networks (actor from supervised pre-training), replay, envs
  chunk(state) -> (state, stats)          lax.scan over `train.steps_per_chunk` batched env steps,
                                          each followed by `ddpg.updates_per_step` gradient updates
`pretrain(cfg, env, key)` fits the actor to the env's pre-training set (`env.pretrain_dataset`).
The agent knows only the Brax Env API (observation and action sizes, `reset`, `step_batch`,
`reset_done`, `done`, `reward`, `info["time_limit"]`, `info["bad_state"]`, `metrics`) and the
env's `action_spec` (output heads, ranges, which action the OU noise drives). The impure outer
loop (progress, logs, checkpoints, signals, evaluation) is `learners.ddpg.trainer`.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from salamander_mjx import optim, parallel
from salamander_mjx.config import Config
from salamander_mjx.learners.ddpg import learner, networks, noise, replay


class TrainState(NamedTuple):
    """Everything a run needs to continue bitwise: saved whole in checkpoints."""

    ddpg: learner.DDPGState
    replay: replay.ReplayState
    env_state: object  # brax State, batched [num_envs]
    noise: jax.Array  # [num_envs, 26] OU state (normalized action units)
    key: jax.Array  # PRNG key
    env_steps: jax.Array  # int32 [] batched env steps taken
    updates: jax.Array  # int32 [] gradient updates done
    ep_return: jax.Array  # [num_envs] return of the running episode
    ep_qmax: jax.Array  # [num_envs] max Q(s, a) of the running episode
    probe_q: jax.Array  # [num_envs] Q(s_t, a_t) where the running critic probe started (`_episode_step`)
    probe_return: jax.Array  # [num_envs] sum_k gamma^k r_{t+k} the probe has collected so far
    probe_discount: jax.Array  # [num_envs] gamma^k for the probe's next reward (1 at its start)
    probe_steps: jax.Array  # int32 [num_envs] steps the probe has run
    probe_trained: jax.Array  # bool [num_envs] the critic had been updated when the probe started


def _normalized_scale(spec) -> np.ndarray:
    """[act] factor from physical to normalized action units, 2 / (high - low)."""
    return 2.0 / (spec.high - spec.low)


def hyperparams(cfg: Config, spec) -> learner.Hyperparams:
    """The traced hyper-parameters; the anchor weight per action dimension [act]: `anchor_weight`,
    times `anchor_drive_factor` on the explored action (the drive) of the env's action `spec`; at
    states the pre-training set does not cover, times `anchor_drive_mud_factor` on the drive
    (`anchor_weight_untaught`, None where the two factors are equal or there is no anchor)."""
    d = cfg.ddpg
    weight = np.full(len(spec.names), d.anchor_weight, np.float32)
    weight[spec.exploration] *= d.anchor_drive_factor
    untaught = None  # the same weight everywhere: the default run's arithmetic is unchanged
    if d.anchor_weight > 0 and d.anchor_drive_mud_factor != d.anchor_drive_factor:
        untaught = weight.copy()
        untaught[spec.exploration] = d.anchor_weight * d.anchor_drive_mud_factor
        untaught = jnp.asarray(untaught)
    return learner.Hyperparams(d.actor_lr, d.critic_lr, d.gamma, d.tau, jnp.asarray(weight), untaught)


def noise_params(cfg: Config, spec):
    """OU (mu, beta, sigma) per action dimension [act], in normalized action units: noise_mu and
    noise_sigma (physical units) on the action `spec.exploration`, noise_sigma_other on the rest."""
    scale = _normalized_scale(spec)
    d, i = cfg.ddpg, spec.exploration
    mu = np.zeros(len(spec.names), np.float32)
    sigma = np.full(len(spec.names), d.noise_sigma_other, np.float32)
    mu[i] = d.noise_mu * scale[i]
    sigma[i] = d.noise_sigma * scale[i]
    return jnp.asarray(mu), jnp.float32(d.noise_beta), jnp.asarray(sigma)


def pretrain(cfg: Config, env, key: jax.Array):
    """Supervised pre-training of the actor on the env's pre-training set (MSE, Adam), Sect. 3.1.
    Returns (actor, losses [epochs] mean training MSE per epoch) as device arrays still being
    computed (JAX dispatch is async): the caller can trace and compile the training chunk
    meanwhile. Data, initialisation and all epochs are one jitted call (one cached executable)."""
    return _pretrain_fn(cfg.train, env)(key)


@functools.lru_cache(maxsize=4)
def _pretrain_fn(t, env):
    n_batches = max(1, t.pretrain_samples // t.pretrain_batch)
    heads = env.action_spec.tanh_heads

    def loss_fn(p, o, y):
        return jnp.mean((networks.actor_apply(p, o, heads) - y) ** 2)

    def run(key):
        k_data, k_init, k_shuffle = jax.random.split(key, 3)
        obs, label = env.pretrain_dataset(t.pretrain_samples, k_data)
        actor = networks.actor_init(k_init, env.observation_size, env.action_size)

        def epoch(carry, k):
            perm = jax.random.permutation(k, t.pretrain_samples)[: n_batches * t.pretrain_batch]
            perm = perm.reshape(n_batches, t.pretrain_batch)

            def batch(carry, idx):
                p, opt = carry
                loss, g = jax.value_and_grad(loss_fn)(p, obs[idx], label[idx])
                p, opt = optim.adam_update(g, opt, p, t.pretrain_lr)
                return (p, opt), loss

            carry, losses = jax.lax.scan(batch, carry, perm)
            return carry, jnp.mean(losses)

        (actor, _), losses = jax.lax.scan(
            epoch, (actor, optim.adam_init(actor)), jax.random.split(k_shuffle, t.pretrain_epochs)
        )
        return actor, losses

    return jax.jit(run)


class TrainFns(NamedTuple):
    init: object
    chunk: object
    env: object


PROBE_HORIZONS = 3.0
"""A critic probe runs ceil(PROBE_HORIZONS / (1 - gamma)) steps (30 at gamma 0.9, 300 at 0.99):
the critic's own value at its end weighs gamma^steps ~ 5 % of the check."""


def probe_length(gamma: float) -> int:
    """Steps of one critic probe for discount `gamma` (`PROBE_HORIZONS`)."""
    return int(np.ceil(PROBE_HORIZONS / (1.0 - gamma)))


class _Episodes(NamedTuple):
    """The running episodes' and critic probes' accounting ([num_envs] each; TrainState's ep_* and
    probe_* fields)."""

    ret: jax.Array
    qmax: jax.Array
    probe_q: jax.Array
    probe_return: jax.Array
    probe_discount: jax.Array
    probe_steps: jax.Array
    probe_trained: jax.Array


def _episode_step(ts: TrainState, q, q_end, reward, done, terminated, gamma: float):
    """The running episodes and critic probes after one step. A probe records the critic's Q(s_t,
    a_t) and then the discounted return the env collects from there, for `probe_length(gamma)`
    steps or until the episode ends; it closes with gamma^k Q(s_{t+k}, pi(s_{t+k})) where it did
    not end by termination (as the TD target bootstraps). Over many probes, the mean Q at their
    starts minus the mean of what they collected is the critic's error on the policy's own data
    (`trainer.critic_health`). Returns (episodes, stats: probe_end [num_envs] bool (a probe of a
    critic already trained closed on a finite step), probe_q, probe_return)."""
    start = ts.probe_steps == 0
    ep = _Episodes(
        ts.ep_return + reward,
        jnp.maximum(ts.ep_qmax, q),
        jnp.where(start, q, ts.probe_q),
        ts.probe_return + ts.probe_discount * reward,
        ts.probe_discount * gamma,
        ts.probe_steps + 1,
        jnp.where(start, ts.updates > 0, ts.probe_trained),
    )
    closes = (ep.probe_steps >= probe_length(gamma)) | done
    tail = jnp.where(terminated > 0, 0.0, ep.probe_discount * q_end)
    end = closes & ep.probe_trained
    return ep, closes, {"probe_end": end, "probe_q": ep.probe_q, "probe_return": ep.probe_return + tail}


def _episode_reset(ep: _Episodes, done, closes) -> _Episodes:
    """Where an episode ended ([num_envs] bool) the next one starts from zero, and where a probe
    closed the next one starts at the next step."""
    return ep._replace(
        ret=jnp.where(done, 0.0, ep.ret),
        qmax=jnp.where(done, -jnp.inf, ep.qmax),
        probe_return=jnp.where(closes, 0.0, ep.probe_return),
        probe_discount=jnp.where(closes, 1.0, ep.probe_discount),
        probe_steps=jnp.where(closes, 0, ep.probe_steps),
    )


def _make_updates(d, hp: learner.Hyperparams, heads, env, devices):
    """(ddpg, replay, key, updates done so far, ready) -> (ddpg, metrics): `d.updates_per_step`
    gradient updates on minibatches of the replay where `ready`, none (zero metrics) otherwise."""

    def updates(ddpg, buf, key, n_done0):
        def body(carry, k):
            ddpg, n_done = carry
            batch = parallel.shard_batch(replay.replay_sample(buf, k, d.batch_size), devices)
            train_actor = learner.actor_trains(n_done, d.critic_warmup_updates)
            taught = None if hp.anchor_weight_untaught is None else env.pretrain_coverage(batch.obs)
            ddpg, m = learner.update(ddpg, batch, hp, heads, train_actor=train_actor, taught=taught)
            return (ddpg, n_done + 1), m

        (ddpg, _), m = jax.lax.scan(body, (ddpg, n_done0), jax.random.split(key, d.updates_per_step))
        return ddpg, m

    def no_updates(ddpg, buf, key, n_done0):  # noqa: ARG001
        z = jnp.zeros(d.updates_per_step, jnp.float32)
        return ddpg, {"critic_loss": z, "actor_loss": z, "q_mean": z, "q_max": z, "actor_trained": z}

    def run(ddpg, buf, key, n_done0, ready):
        ddpg, m = jax.lax.cond(
            ready, lambda x: updates(x, buf, key, n_done0), lambda x: no_updates(x, buf, key, n_done0), ddpg
        )
        trained = m.pop("actor_trained")
        stats = {k: jnp.mean(v) for k, v in m.items()}
        # The actor loss averaged over the updates that trained the actor (nan if none did).
        stats["actor_loss"] = jnp.sum(m["actor_loss"] * trained) / jnp.sum(trained)
        return ddpg, stats

    return run


def make_train(cfg: Config, env) -> TrainFns:
    """Pure training functions for `cfg` on `env` (see module docstring)."""
    n, d, t = cfg.train.num_envs, cfg.ddpg, cfg.train
    devices = parallel.env_devices(n, env.backend)  # the env batch's (`shardings`), and the minibatch's
    hp = hyperparams(cfg, env.action_spec)
    heads = env.action_spec.tanh_heads
    mu, beta, sigma = noise_params(cfg, env.action_spec)
    v_reset = jax.vmap(env.reset)
    v_reset_done = jax.vmap(env.reset_done)
    i_explore = env.action_spec.exploration
    episode_sd = d.noise_episode_sd * float(_normalized_scale(env.action_spec)[i_explore])
    gradient_updates = _make_updates(d, hp, heads, env, devices)

    def episode_noise(x: jax.Array, key: jax.Array, new_episode: jax.Array) -> jax.Array:
        """Redraw the explored action's OU state, mu + N(0, noise_episode_sd), where an episode
        starts ([num_envs] bool): each episode explores its own held offset of the drive."""
        draw = mu[i_explore] + episode_sd * jax.random.normal(key, x.shape[:1], x.dtype)
        return x.at[:, i_explore].set(jnp.where(new_episode, draw, x[:, i_explore]))

    def init(key: jax.Array, actor=None) -> TrainState:
        k_net, k_env, k_run = jax.random.split(key, 3)
        ddpg = learner.init(k_net, env.observation_size, env.action_size, actor=actor, n_critics=d.critics)
        buf = replay.replay_init(d.replay_capacity, env.observation_size, env.action_size)
        env_state = v_reset(jax.random.split(k_env, n))
        z = jnp.zeros(n, jnp.float32)
        x0 = jnp.broadcast_to(mu, (n, env.action_size)).astype(jnp.float32)
        if d.noise_episode_sd > 0:
            x0 = episode_noise(x0, jax.random.fold_in(k_run, 1), jnp.ones(n, bool))
        ep = _Episodes(
            z, jnp.full(n, -jnp.inf, jnp.float32), z, z, jnp.ones(n, jnp.float32), jnp.zeros(n, jnp.int32),
            jnp.zeros(n, bool),
        )
        return TrainState(ddpg, buf, env_state, x0, k_run, jnp.int32(0), jnp.int32(0), *ep)

    def one_step(ts: TrainState, _):
        key, k_noise, k_upd = jax.random.split(ts.key, 3)
        s = ts.env_state
        a_pi = networks.actor_apply(ts.ddpg.actor, s.obs, heads)
        x = noise.ou_step(ts.noise, k_noise, mu, beta, sigma, env.dt)
        a = jnp.clip(a_pi + x, -1.0, 1.0)
        nxt = env.step_batch(s, a)
        bad = nxt.info["bad_state"] > 0
        truncated = nxt.info["time_limit"] > 0
        done = nxt.done > 0
        terminated = (done & ~truncated).astype(jnp.float32)
        # A step that ended in an exploding state is not learned from (its next state is a reset).
        buf = replay.replay_add(
            ts.replay, replay.Transition(s.obs, a, nxt.reward, nxt.obs, terminated), valid=~bad
        )
        q = networks.critic_apply(ts.ddpg.critic, s.obs, a)
        a_end = networks.actor_apply(ts.ddpg.actor, nxt.obs, heads)
        q_end = networks.critic_apply(ts.ddpg.critic, nxt.obs, a_end)
        ep, closes, probe = _episode_step(ts, q, q_end, nxt.reward, done, terminated, d.gamma)
        stats = {
            "done": done,
            "return": ep.ret,
            "qmax": ep.qmax,
            **probe,
            "reached": nxt.info["reached"] > 0,
            "bad": bad,
            "reward": nxt.reward,
            **{f"env/{k}": v for k, v in nxt.metrics.items()},
        }
        env_state = v_reset_done(nxt)  # finished envs restart at the start line (terrain kept)
        if d.noise_episode_sd > 0:  # static: the default run's key stream is unchanged
            key, k_ep = jax.random.split(key)
            x = episode_noise(x, k_ep, done)
        env_steps = ts.env_steps + 1
        ready = (env_steps > d.warmup_steps) & (buf.size >= d.batch_size) & (d.updates_per_step > 0)
        ddpg, m = gradient_updates(ts.ddpg, buf, k_upd, ts.updates, ready)
        stats.update(m)
        stats["updated"] = ready
        n_updates = ts.updates + jnp.where(ready, d.updates_per_step, 0).astype(jnp.int32)
        ts = TrainState(ddpg, buf, env_state, x, key, env_steps, n_updates, *_episode_reset(ep, done, closes))
        return ts, stats

    def chunk(ts: TrainState):
        return jax.lax.scan(one_step, ts, None, length=t.steps_per_chunk)

    return TrainFns(init, chunk, env)


def shardings(ts: TrainState, backend: str = "mjx"):
    """Where each leaf of a TrainState lives: env-batched parts (env state, noise, running
    episode stats) sharded over the devices (one CPU device per core; `parallel.env_devices`:
    as many as divide the batch, one for the physics backend "c"), the rest replicated."""
    devices = parallel.env_devices(ts.noise.shape[0], backend)
    if len(devices) == 1:
        one = jax.sharding.SingleDeviceSharding(devices[0])
        return jax.tree.map(lambda _: one, ts)
    sh = parallel.env_sharding(devices)
    rep = NamedSharding(sh.mesh, PartitionSpec())
    out = jax.tree.map(lambda _: rep, ts)
    names = ("env_state", "noise", "ep_return", "ep_qmax", *(f for f in ts._fields if f.startswith("probe_")))
    return out._replace(**{k: jax.tree.map(lambda _: sh, getattr(ts, k)) for k in names})


def place(ts: TrainState, backend: str = "mjx") -> TrainState:
    """Commit the state to the devices (`shardings`). Applied to every chunk's input so that its
    placement, and so the compiled chunk, never changes between calls (an uncommitted input
    compiles a second executable). Over several processes, from host copies where a leaf is
    still this process's own (`parallel.place`)."""
    return parallel.place(ts, shardings(ts, backend))


def abstract(ts: TrainState, backend: str = "mjx"):
    """Shapes, dtypes and placements of `ts` without waiting for its values: lets the chunk be
    traced and compiled while the state (e.g. the pre-training) is still being computed."""
    placed = shardings(ts, backend)
    return jax.tree.map(lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s), ts, placed)
