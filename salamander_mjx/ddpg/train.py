"""DDPG training of thousands of salamanders: pre-training, jitted collect-and-update chunks, eval.

`make_train(cfg)` returns pure, jittable functions (PureJaxRL / Brax style):
  init(key) -> TrainState                 networks (actor from supervised pre-training), replay, envs
  chunk(state) -> (state, stats)          lax.scan over `train.steps_per_chunk` batched env steps,
                                          each followed by `ddpg.updates_per_step` gradient updates
The impure outer loop (progress, logs, checkpoints, signals) is experiments/train.py.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx import cpg, parallel
from salamander_mjx.config import Config
from salamander_mjx.ddpg import learner, networks, noise, nstep, optim, replay
from salamander_mjx.env import CRITIC_FEATURES, SalamanderEnv
from jax.sharding import NamedSharding, PartitionSpec

DRIVE = cpg.PARAM_NAMES.index("drive")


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
    window: nstep.Window  # [num_envs, n_step, ...] the last n_step one-step transitions per env


def hyperparams(cfg: Config) -> learner.Hyperparams:
    d = cfg.ddpg
    return learner.Hyperparams(d.actor_lr, d.critic_lr, d.gamma, d.tau, d.anchor_weight, d.anchor_ground_factor,
                               d.smooth_weight)


def noise_params(cfg: Config):
    """OU (mu, beta, sigma) per action dimension [26], in normalized action units."""
    scale = 2.0 / (cpg.PARAM_HIGH - cpg.PARAM_LOW)  # physical -> normalized
    d = cfg.ddpg
    mu = np.zeros(26, np.float32)
    sigma = np.full(26, d.noise_sigma_other, np.float32)
    mu[DRIVE] = d.noise_mu * scale[DRIVE]
    sigma[DRIVE] = d.noise_sigma * scale[DRIVE]
    return jnp.asarray(mu), jnp.float32(d.noise_beta), jnp.asarray(sigma)


def pretrain_dataset(cfg: Config, key: jax.Array):
    """Sect. 3.1: random states on firm ground (x in [-1, 1], y in [-0.5, 6] m, planar velocities
    in [-0.3, 0.3] m/s, ground one-hot) labelled with the Table 1 ground parameters (as actions)."""
    return _pretrain_data(cfg.train.pretrain_samples, key)


def _pretrain_data(n: int, key: jax.Array):
    kx, ky, kv = jax.random.split(key, 3)
    x = jax.random.uniform(kx, (n, 1), minval=-1.0, maxval=1.0)
    y = jax.random.uniform(ky, (n, 1), minval=-0.5, maxval=6.0)
    v = jax.random.uniform(kv, (n, 2), minval=-0.3, maxval=0.3)
    onehot = jnp.tile(jnp.array([[1.0, 0.0, 0.0]]), (n, 1))
    obs = jnp.concatenate([onehot, x, y, v], axis=1)
    label = jnp.broadcast_to(cpg.to_action(cpg.PAPER_GROUND), (n, 26))
    return obs, label


def pretrain(cfg: Config, key: jax.Array):
    """Supervised pre-training of the actor on PAPER_GROUND (MSE, Adam). Returns (actor, losses
    [epochs] mean training MSE per epoch, numpy)."""
    actor, losses = pretrain_async(cfg, key)
    return actor, np.asarray(losses)


def pretrain_async(cfg: Config, key: jax.Array):
    """`pretrain` without waiting: returns (actor, losses) as device arrays still being computed,
    so the caller can trace and compile the training chunk meanwhile (JAX dispatch is async).
    Data, initialisation and all epochs are one jitted call (one cached executable)."""
    return _pretrain_fn(cfg.train)(key)


@functools.lru_cache(maxsize=4)
def _pretrain_fn(t):
    n_batches = max(1, t.pretrain_samples // t.pretrain_batch)

    def loss_fn(p, o, y):
        return jnp.mean((networks.actor_apply(p, o) - y) ** 2)

    def run(key):
        k_data, k_init, k_shuffle = jax.random.split(key, 3)
        obs, label = _pretrain_data(t.pretrain_samples, k_data)
        actor = networks.actor_init(k_init)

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

        (actor, _), losses = jax.lax.scan(epoch, (actor, optim.adam_init(actor)),
                                          jax.random.split(k_shuffle, t.pretrain_epochs))
        return actor, losses

    return jax.jit(run)


class TrainFns(NamedTuple):
    init: object
    chunk: object
    env: SalamanderEnv


def make_train(cfg: Config, env: SalamanderEnv | None = None) -> TrainFns:
    """Pure training functions for `cfg` (see module docstring)."""
    env = env or SalamanderEnv(cfg)
    n, d, t = cfg.train.num_envs, cfg.ddpg, cfg.train
    hp = hyperparams(cfg)
    mu, beta, sigma = noise_params(cfg)
    v_reset = jax.vmap(env.reset)
    v_step = env.step_batch
    privileged = d.critic_state == "privileged"
    obs_size = env.observation_size + (len(CRITIC_FEATURES) if privileged else 0)  # what the replay holds
    v_features = jax.vmap(env.critic_features)

    def critic_obs(state):  # [n, obs_size]: the critic's state (the actor reads its first 7)
        return jnp.concatenate([state.obs, v_features(state)], axis=-1) if privileged else state.obs

    def start_y(key):  # [n] where training episodes start along the course [m]
        return jax.random.uniform(key, (n,), jnp.float32, 0.0, t.reset_y_max)

    def init(key: jax.Array, actor=None) -> TrainState:
        k_net, k_env, k_run = jax.random.split(key, 3)
        ddpg = learner.init(k_net, env.observation_size, env.action_size, actor=actor, n_critics=d.critics,
                            critic_obs_size=obs_size)
        buf = replay.replay_init(d.replay_capacity, obs_size, env.action_size)
        if t.reset_y_max > 0:
            k_env, k_y = jax.random.split(k_env)
            env_state = v_reset(jax.random.split(k_env, n), None, start_y(k_y))
        else:
            env_state = v_reset(jax.random.split(k_env, n))
        z = jnp.zeros(n, jnp.float32)
        ts = TrainState(ddpg, buf, env_state, jnp.broadcast_to(mu, (n, 26)).astype(jnp.float32), k_run,
                        jnp.int32(0), jnp.int32(0), z, jnp.full(n, -jnp.inf, jnp.float32),
                        nstep.window_init(d.n_step, n, obs_size, env.action_size))
        return ts

    def one_step(ts: TrainState, _):
        key, k_noise, k_upd = jax.random.split(ts.key, 3)
        s = ts.env_state
        obs = s.obs
        a_pi = networks.actor_apply(ts.ddpg.actor, obs)
        x = noise.ou_step(ts.noise, k_noise, mu, beta, sigma, env.dt)
        a = jnp.clip(a_pi + x, -1.0, 1.0)
        nxt = v_step(s, a)
        bad = nxt.info["bad_state"] > 0
        truncated = nxt.info["truncation"] > 0
        done = nxt.done > 0
        terminated = (done & ~truncated).astype(jnp.float32)
        obs_c = critic_obs(s)
        tr = replay.Transition(obs_c, a, nxt.reward, critic_obs(nxt), terminated, jnp.ones_like(terminated))
        window = nstep.window_push(ts.window, tr, done, ~bad)
        tr_n, ok = nstep.window_transition(window, hp.gamma)
        buf = replay.replay_add(ts.replay, tr_n, valid=ok)
        q = networks.critic_apply(ts.ddpg.critic, obs_c, a)
        ep_return = ts.ep_return + nxt.reward
        ep_qmax = jnp.maximum(ts.ep_qmax, q)
        stats = {"done": done, "return": ep_return, "qmax": ep_qmax, "reached": nxt.info["reached"] > 0,
                 "progress": nxt.obs[:, 4], "bad": bad, "reward": nxt.reward, "drive": cpg.from_action(a)[:, DRIVE],
                 "in_mud": nxt.obs[:, 1]}
        # Auto-reset finished envs to the start line, or along the course with train.reset_y_max (terrain kept).
        if t.reset_y_max > 0:
            key, k_y = jax.random.split(key)
            fresh = v_reset(nxt.info["rng"], nxt.info["terrain"], start_y(k_y))
        else:
            fresh = v_reset(nxt.info["rng"], nxt.info["terrain"])
        pick = lambda f, c: jnp.where(done.reshape((-1,) + (1,) * (c.ndim - 1)), f, c)  # noqa: E731
        env_state = jax.tree.map(pick, fresh, nxt)
        ep_return = jnp.where(done, 0.0, ep_return)
        ep_qmax = jnp.where(done, -jnp.inf, ep_qmax)
        env_steps = ts.env_steps + 1

        def updates(ddpg):
            def body(carry, k):
                ddpg, n_done = carry
                batch = parallel.shard_batch(replay.replay_sample(buf, k, d.batch_size))
                train_actor = learner.actor_trains(n_done, d.critic_warmup_updates, d.policy_delay)
                move_target = learner.critic_target_moves(n_done, d.critic_warmup_updates, d.policy_delay)
                ddpg, m = learner.update(ddpg, batch, hp, train_actor=train_actor, update_critic_target=move_target)
                return (ddpg, n_done + 1), m
            (ddpg, _), m = jax.lax.scan(body, (ddpg, ts.updates), jax.random.split(k_upd, d.updates_per_step))
            return ddpg, m

        def no_updates(ddpg):
            z = jnp.zeros(d.updates_per_step, jnp.float32)
            return ddpg, {"critic_loss": z, "actor_loss": z, "q_mean": z, "q_max": z, "actor_trained": z}

        ready = (env_steps > d.warmup_steps) & (buf.size >= d.batch_size) & (d.updates_per_step > 0)
        ddpg, m = jax.lax.cond(ready, updates, no_updates, ts.ddpg)
        trained = m.pop("actor_trained")
        stats.update({k: jnp.mean(v) for k, v in m.items()})
        # The actor loss averaged over the updates that trained the actor (nan if none did).
        stats["actor_loss"] = jnp.sum(m["actor_loss"] * trained) / jnp.sum(trained)
        stats["updated"] = ready
        ts = TrainState(ddpg, buf, env_state, x, key, env_steps,
                        ts.updates + jnp.where(ready, d.updates_per_step, 0).astype(jnp.int32), ep_return, ep_qmax,
                        window)
        return ts, stats

    def chunk(ts: TrainState):
        return jax.lax.scan(one_step, ts, None, length=t.steps_per_chunk)

    return TrainFns(init, chunk, env)


def shardings(ts: TrainState):
    """Where each leaf of a TrainState lives: env-batched parts (env state, noise, running
    episode stats, n-step window) sharded over the devices (one CPU device per core), the rest
    replicated."""
    if jax.device_count() == 1:
        one = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        return jax.tree.map(lambda _: one, ts)
    sh = parallel.env_sharding()
    rep = NamedSharding(sh.mesh, PartitionSpec())
    parallel.check_divisible(ts.noise.shape[0])
    out = jax.tree.map(lambda _: rep, ts)
    batched = jax.tree.map(lambda _: sh, (ts.env_state, ts.noise, ts.ep_return, ts.ep_qmax, ts.window))
    window = batched[4]._replace(count=rep)
    return out._replace(env_state=batched[0], noise=batched[1], ep_return=batched[2], ep_qmax=batched[3],
                        window=window)


def place(ts: TrainState) -> TrainState:
    """Commit the state to the devices (`shardings`). Applied to every chunk's input so that its
    placement, and so the compiled chunk, never changes between calls (an uncommitted input
    compiles a second executable)."""
    return jax.device_put(ts, shardings(ts))


def abstract(ts: TrainState):
    """Shapes, dtypes and placements of `ts` without waiting for its values: lets the chunk be
    traced and compiled while the state (e.g. the pre-training) is still being computed."""
    return jax.tree.map(lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s), ts, shardings(ts))


def evaluate(cfg: Config, env: SalamanderEnv, policy, n_episodes: int):
    """Deterministic episodes from the start line; `policy(obs [n, 7]) -> action [n, 26]`, or a
    pair `(fn, params)` with `fn(params, obs) -> action` (params are passed to the compiled
    rollout as arguments, not baked into it as constants).

    Returns dict: success_rate, reached [n], outcome (fractions of episodes that reached the target,
    left the course sideways, fell behind the start, ended in an exploding physics state
    (`bad_state`), hit the time limit), progress [n] (y at the
    episode's end minus y at the start) [m], time_to_target [n] (nan if not
    reached), mean_params_ground / mean_params_mud [26] (physical units, Table 1 order; nan if the
    policy never saw that terrain), trace (xy [T, n, 2], drive [T, n], NaN after each episode's end)
    for plots.
    """
    return evaluate_many(cfg, env, [policy], n_episodes)[0]


def evaluate_many(cfg: Config, env: SalamanderEnv, policies, n_episodes: int):
    """`evaluate` for several policies in one batched rollout of len(policies) * n_episodes envs
    (one compile, one wider batch): each policy gets the same n_episodes starts (episode i starts
    from the same CPG phases for every policy), so their results are paired. Returns one dict per
    policy, as `evaluate`."""
    pol = [p if isinstance(p, tuple) else (lambda _, o, f=p: f(o), None) for p in policies]
    k = len(pol)
    n_steps = int(round(cfg.task.episode_length_s / env.dt))
    keys = jax.random.split(jax.random.PRNGKey(cfg.seed), n_episodes)
    s0 = jax.vmap(env.reset)(jnp.concatenate([keys] * k))

    def body(carry, _, params):
        s, alive = carry
        a = jnp.concatenate([fn(pr, s.obs[i * n_episodes:(i + 1) * n_episodes])
                             for i, (fn, pr) in enumerate(zip([f for f, _ in pol], params))])
        p = cpg.from_action(a)
        nxt = env.step_batch(s, a)
        out = {"alive": alive, "reached": (nxt.info["reached"] > 0) & alive, "params": p,
               "mud": s.obs[:, 1] > 0.5, "xy": nxt.obs[:, 3:5], "bad": (nxt.info["bad_state"] > 0) & alive,
               "flipped": (jax.vmap(env.uprightness)(nxt.pipeline_state) < 0.0) & alive}
        return (nxt, alive & ~(nxt.done > 0)), out

    @jax.jit
    def run(s, params):
        return jax.lax.scan(functools.partial(body, params=params), (s, jnp.ones(k * n_episodes, bool)), None,
                            length=n_steps)[1]

    params = [pr for _, pr in pol]
    if jax.device_count() > 1 and (k * n_episodes) % jax.device_count() == 0:
        # Episodes split over the devices (one per core), the policies' weights on every device.
        s0 = parallel.shard_envs(s0)
        params = jax.device_put(params, NamedSharding(parallel.env_sharding().mesh, PartitionSpec()))
    else:  # all on the first device (weights trained on several devices come back from all of them)
        params = jax.device_put(params, jax.devices()[0])
    o_all = jax.tree.map(np.asarray, run(s0, params))
    y0_all = np.asarray(s0.obs[:, 4])
    sl = lambda i: slice(i * n_episodes, (i + 1) * n_episodes)  # noqa: E731
    return [_episode_results(cfg, env, {kk: v[:, sl(i)] for kk, v in o_all.items()}, y0_all[sl(i)])
            for i in range(k)]


def _episode_results(cfg: Config, env: SalamanderEnv, o, y0):
    """The `evaluate` dict from one policy's recorded rollout o (each [T, n, ..])."""
    n_episodes = o["alive"].shape[1]
    reached = o["reached"].any(axis=0)
    first = np.where(reached, o["reached"].argmax(axis=0) + 1, -1)
    alive, mud = o["alive"], o["mud"]

    def mean_params(mask):
        w = (mask & alive)[..., None]
        cnt = w.sum(axis=(0, 1))
        return np.where(cnt > 0, (o["params"] * w).sum(axis=(0, 1)) / np.maximum(cnt, 1), np.nan)

    xy = o["xy"]
    # Each episode's last step: where it reached the target, left the course, or ran out of time
    # (envs keep stepping after `done` in this scan; those steps are masked out).
    last = alive.sum(axis=0) - 1
    flipped = o["flipped"].any(axis=0)
    bad = o["bad"].any(axis=0)  # the physics exploded: the env was reset in place, so its last xy is the
    last = np.where(bad, last - 1, last)  # start; such an episode ends where it was one step before
    end_xy = np.where((last >= 0)[:, None], xy[np.maximum(last, 0), np.arange(n_episodes)],
                      np.stack([np.zeros(n_episodes), y0], 1))
    t = cfg.task
    left = ~reached & ~bad & (np.abs(end_xy[:, 0]) > t.course_half_width)
    behind = ~reached & ~bad & ~left & (end_xy[:, 1] < -t.behind_limit)
    return {
        "success_rate": float(reached.mean()),
        "reached": reached,
        "outcome": {"reached": float(reached.mean()), "left_side": float(left.mean()),
                    "behind": float(behind.mean()), "bad_state": float(bad.mean()),
                    "time_limit": float((~reached & ~left & ~behind & ~bad).mean())},
        # Turned upside down (a girdle's up vector below the horizontal) at some step of the episode;
        # not an outcome of its own (a flipped robot may still reach the target or leave the course).
        "flipped_rate": float(flipped.mean()),
        "flipped": flipped,
        "progress": end_xy[:, 1] - y0,
        "time_to_target": np.where(reached, first * env.dt, np.nan),
        "mean_params_ground": mean_params(~mud),
        "mean_params_mud": mean_params(mud),
        # NaN after each episode's end, so plots stop where the episode did.
        "trace": {"xy": np.where((alive & ~o["bad"])[..., None], xy, np.nan), "drive": np.where(alive, o["params"][:, :, DRIVE], np.nan)},
    }
