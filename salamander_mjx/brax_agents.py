"""Brax's own agents (PPO, SAC) trained on the salamander env at our DDPG's budget; their
checkpoints as `policy.Policy`s, so they are evaluated exactly like ours.

    kw = brax_agents.settings("sac", cfg)                 # brax ...train(**kw) arguments
    brax_agents.train("sac", cfg, seed=0, out="runs/compare/sac/seed-0")
    pol = brax_agents.policy("runs/compare/sac/seed-0")   # the latest checkpoint, deterministic
    brax_agents.checkpoints("runs/compare/sac/seed-0")    # [(env_steps, path), ...]

The budget is the config's DDPG budget (`train.num_envs` parallel envs, `train.total_env_steps`
env steps, discount `ddpg.gamma`); SAC also gets DDPG's batch, updates per batched env step,
warm-up, replay size and tau, so the two off-policy learners do the same number of gradient
updates on the same data. Both agents get their own Brax networks (PPO 4 x 32 swish policy, SAC
256-256 ReLU), observation normalisation and Adam at 3e-4 (the SAC and PPO papers' step size; these
and PPO's unroll, epochs and entropy cost are the config's `brax` section, `config.BraxConfig`);
neither gets our supervised pre-training on PAPER_GROUND (DDPG's actor starts from it), which is
the comparison's one deliberate asymmetry: they are Brax's agents as a Brax user runs them.
Checkpoints (Brax's own, orbax) are written at `n_points(cfg)` evenly spaced env-step counts,
like DDPG's learning curve (`train.curve_every`), and `progress.json` records after each of them
the env steps, Brax's training wall-clock and the wall-clock since the run started.
"""

from __future__ import annotations

import json
import pathlib
import time

from salamander_mjx import rundir
from salamander_mjx.config import Config

AGENTS = ("ppo", "sac")
_CONFIG_FILE = {"ppo": "ppo_network_config.json", "sac": "sac_network_config.json"}


def _check_agent(agent: str) -> str:
    if agent not in AGENTS:
        raise ValueError(f"brax_agents: agent={agent!r}: allowed {', '.join(AGENTS)}")
    return agent


def n_points(cfg: Config) -> int:
    """Learning-curve points (checkpoints) of a run: as many as DDPG's curve has."""
    t = cfg.train
    per_point = max(1, t.curve_every) * t.steps_per_chunk * t.num_envs
    return max(1, t.total_env_steps // per_point)


def episode_steps(cfg: Config) -> int:
    """Control steps in an episode (Brax's `episode_length`)."""
    return max(1, round(cfg.task.episode_length_s / cfg.sim.ctrl_dt))


def settings(agent: str, cfg: Config, seed: int = 0) -> dict:
    """Keyword arguments of Brax's `ppo.train` / `sac.train` (except environment and callbacks)."""
    import jax

    _check_agent(agent)
    t, d, b = cfg.train, cfg.ddpg, cfg.brax
    # The C backend steps the whole batch on its own thread pool from one host callback; in Brax's
    # pmap over several CPU devices the devices' callbacks deadlocked (SAC at 1024 envs on 2 devices:
    # every thread idle, both callbacks waiting on their inputs' transfer to CPU device 0). One
    # device, as `parallel.env_devices` gives the DDPG trainer.
    devices = 1 if cfg.sim.backend == "c" else jax.local_device_count()
    common = dict(
        max_devices_per_host=devices,
        num_timesteps=t.total_env_steps,
        num_envs=t.num_envs,
        episode_length=episode_steps(cfg),
        discounting=d.gamma,
        learning_rate=b.learning_rate,
        normalize_observations=b.normalize_observations,
        num_evals=n_points(cfg) + 1,  # Brax's first evaluation is before any training
        num_eval_envs=devices,  # Brax's own evaluation is not used (ours is): keep it cheap
        seed=seed,
    )
    if agent == "sac":
        return dict(
            common,
            batch_size=d.batch_size,
            grad_updates_per_step=max(1, d.updates_per_step // t.steps_per_chunk),
            min_replay_size=d.warmup_steps * t.num_envs,
            max_replay_size=min(d.replay_capacity, t.total_env_steps + t.num_envs),
            tau=d.tau,
        )
    per_device = t.num_envs // devices  # Brax splits each device's unrolls into the minibatches
    minibatches = next(m for m in (8, 4, 2, 1) if per_device % m == 0)
    return dict(
        common,
        unroll_length=b.ppo_unroll_length,
        batch_size=t.num_envs // minibatches,
        num_minibatches=minibatches,
        num_updates_per_batch=b.ppo_updates_per_batch,
        entropy_cost=b.ppo_entropy_cost,
    )


def is_done(out) -> bool:
    """Whether `out` holds a finished run."""
    return (pathlib.Path(out) / "done.json").is_file()


def train(agent: str, cfg: Config, seed: int, out, log=print) -> dict:
    """Train `agent` on the registered env (`brax.envs.get_environment("salamander", config=cfg)`)
    with Brax's trainer, unchanged, into `out` (checkpoints/, progress.json, done.json); returns
    done.json's content, which also records Brax's own final actions on `probe_observations()` and
    how far the policy read back from the last checkpoint is from them. A finished run is not re-trained; an
    unfinished one (crash, kill) restarts from scratch (Brax's trainers do not resume mid-run), its
    old checkpoints moved aside to checkpoints.interrupted-<time>, not deleted."""
    import jax
    import numpy as np
    from brax import envs

    import salamander_mjx  # noqa: F401  (registers "salamander" with Brax)
    from salamander_mjx import policy as policy_lib

    _check_agent(agent)
    out = pathlib.Path(out).resolve()  # orbax needs absolute paths
    if is_done(out):
        return rundir.load_json(out / "done.json")
    ckpt = out / "checkpoints"
    if ckpt.exists():
        ckpt.rename(out / f"checkpoints.interrupted-{int(time.time())}")
    out.mkdir(parents=True, exist_ok=True)
    kw = settings(agent, cfg, seed)
    rundir.save_json(out / "settings.json", {"agent": agent, "seed": seed, "brax": kw})
    rows: list[dict] = []
    t0 = time.perf_counter()

    def progress(step, metrics):
        rows.append(
            {
                "env_steps": int(step),
                "training_wall_s": float(metrics.get("training/walltime", float("nan"))),
                "elapsed_s": time.perf_counter() - t0,
                "brax_eval_reward": float(metrics.get("eval/episode_reward", float("nan"))),
            }
        )
        rundir.save_json(out / "progress.json", rows)
        log(f"{agent} seed {seed}: {int(step)} env steps, {rows[-1]['elapsed_s']:.0f} s")

    env = envs.get_environment("salamander", config=cfg)  # the registered env, as a Brax user finds it
    if agent == "ppo":
        from brax.training.agents.ppo import train as ppo

        make_policy, params, _ = ppo.train(
            environment=env, progress_fn=progress, save_checkpoint_path=str(ckpt), **kw
        )
    else:
        from brax.training.agents.sac import train as sac

        make_policy, params, _ = sac.train(
            environment=env, progress_fn=progress, checkpoint_logdir=str(ckpt), **kw
        )
    wall = time.perf_counter() - t0
    # Brax's own final policy against ours read back from the last checkpoint, on probe inputs.
    obs = probe_observations()
    theirs = np.asarray(make_policy(params, deterministic=True)(obs, jax.random.PRNGKey(0))[0])
    ours = np.asarray(policy_lib.act(policy(out), obs))
    done = {
        "agent": agent,
        "seed": seed,
        "wall_s": wall,
        "progress": rows,
        "params_finite": all(bool(np.all(np.isfinite(np.asarray(x)))) for x in jax.tree.leaves(params)),
        "probe_actions": theirs,
        "checkpoint_policy_max_diff": float(np.max(np.abs(ours - theirs))),
    }
    rundir.save_json(out / "done.json", done)
    return done


def probe_observations():
    """Fixed observations [8, 7] (terrain one-hot [3], x, y, vx, vy in their ranges) on which a
    finished run records Brax's own final actions, to check the checkpoint read-back against."""
    import jax
    import jax.numpy as jnp

    from salamander_mjx import env as env_lib

    u = jax.random.uniform(jax.random.PRNGKey(7), (8, 4), minval=-1.0, maxval=1.0)
    kind = jnp.arange(8, dtype=jnp.int32) % 2  # ground, mud, ground, ...
    xy_vel = u * jnp.array([2.0, 4.0, 0.3, 0.3])  # x, y [m], vx, vy [m/s]
    return jax.vmap(env_lib.make_observation)(kind, xy_vel[:, :2], xy_vel[:, 2:])


def checkpoints(out) -> list[tuple[int, pathlib.Path]]:
    """A run's checkpoints as (env steps, directory), oldest first."""
    d = pathlib.Path(out) / "checkpoints"
    found = [(int(p.name), p) for p in d.iterdir() if p.is_dir() and p.name.isdigit()] if d.is_dir() else []
    return sorted(found)


_APPLY: dict = {}


def _apply(agent: str, config_path: pathlib.Path):
    """One jittable (params, obs) -> deterministic action per network (cached on the saved network
    config, so the policies of one agent share one compiled rollout)."""
    key = (agent, config_path.read_text())
    if key not in _APPLY:
        import jax
        from brax.training import checkpoint as brax_ckpt

        if agent == "ppo":
            from brax.training.agents.ppo import networks as nets

            factory = nets.make_ppo_networks
        else:
            from brax.training.agents.sac import networks as nets

            factory = nets.make_sac_networks
        make_policy = nets.make_inference_fn(brax_ckpt.get_network(_network_config(config_path), factory))

        def apply(params, obs):
            action, _ = make_policy(params, deterministic=True)(obs, jax.random.PRNGKey(0))
            return action

        _APPLY[key] = apply
    return _APPLY[key]


def _network_config(path: pathlib.Path):
    """Brax's saved network config, read as `brax.training.checkpoint.load_config` does, except that
    a kernel initializer saved as null (Brax's default) stays unset (Brax 0.14.2's load_config
    looks null up in its registry and raises KeyError) and the observation size, saved as a
    {"shape": [7], "dtype": ...} record, is read back as the flat size 7 its network factories take."""
    from brax.training import networks
    from ml_collections import config_dict

    d = json.loads(path.read_text())
    kw = d["network_factory_kwargs"]
    if isinstance(kw.get("activation"), str):
        kw["activation"] = networks.ACTIVATION[kw["activation"]]
    for k in [k for k, v in kw.items() if k.endswith("kernel_init_fn")]:
        if kw[k] is None:
            del kw[k]
        else:
            kw[k] = networks.KERNEL_INITIALIZER[kw[k]]
    if isinstance(d.get("observation_size"), dict):
        (d["observation_size"],) = d["observation_size"]["shape"]
    return config_dict.create(**d)


def _agent_of(ckpt: pathlib.Path) -> str:
    for agent, fname in _CONFIG_FILE.items():
        if (ckpt / fname).is_file():
            return agent
    raise ValueError(f"brax_agents: {str(ckpt)!r} holds no Brax PPO or SAC checkpoint")


def policy(path, name: str | None = None):
    """A deterministic `policy.Policy` from a Brax checkpoint directory, or a run directory (its
    latest checkpoint)."""
    from brax.training import checkpoint as brax_ckpt

    from salamander_mjx import policy as policy_lib

    p = pathlib.Path(path).resolve()
    if not any((p / f).is_file() for f in _CONFIG_FILE.values()):
        found = checkpoints(p)
        if not found:
            raise ValueError(f"brax_agents: {str(path)!r} is neither a Brax checkpoint nor a run with one")
        p = found[-1][1]
    agent = _agent_of(p)
    params = brax_ckpt.load(p)
    apply = _apply(agent, p / _CONFIG_FILE[agent])
    return policy_lib.function(apply, tuple(params[:2]), name or agent.upper())
