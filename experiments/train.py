"""Train DDPG salamanders to cross firm ground into mud (supervised pre-training, then DDPG).

    python -m experiments.train [--config NAME] [--out DIR] [--resume DIR] [key=value ...]

Writes a run directory: config.yaml, metrics.jsonl, TensorBoard events (tb/), checkpoints/,
plots/*.png and eval.json. SIGTERM or Ctrl-C saves a checkpoint and exits cleanly; `--resume DIR`
continues a run from its latest checkpoint (bitwise identical to an uninterrupted run).
"""

from __future__ import annotations

import time

_T_LAUNCH = time.time()  # start-up time is a reported figure

import argparse
import json
import os
import pathlib
import signal
import sys

import numpy as np
import yaml

from experiments._setup import set_cpu_devices, setup_jax


class _Stop:
    requested = False

    @classmethod
    def handler(cls, signum, frame):  # noqa: ARG003
        cls.requested = True


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="default", help="preset in configs/ or a YAML path")
    ap.add_argument("--out", default=None, help="run directory (default runs/<config>-<time>)")
    ap.add_argument("--resume", default=None, help="continue the run in this directory")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. ddpg.tau=0.005")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = _args(argv)
    set_cpu_devices()
    setup_jax()
    import salamander_mjx as sm
    from salamander_mjx import config as C

    try:
        if args.resume:
            run = pathlib.Path(args.resume)
            if not (run / "config.yaml").is_file():
                raise sm.ConfigError(f"--resume {run}: no config.yaml there (not a run directory)")
            if args.overrides:
                raise sm.ConfigError("--resume: overrides are not allowed (the run's config.yaml is used)")
            cfg = C.from_dict(yaml.safe_load((run / "config.yaml").read_text()))
        else:
            cfg = sm.load_config(args.config, args.overrides)
            run = pathlib.Path(args.out or f"runs/{pathlib.Path(args.config).stem}-{time.strftime('%Y%m%d-%H%M%S')}")
    except sm.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, _Stop.handler)
    signal.signal(signal.SIGINT, _Stop.handler)
    try:
        return _train(cfg, run, bool(args.resume))
    except ValueError as e:  # incompatible or corrupt checkpoint, bad sizes
        print(f"error: {e}", file=sys.stderr)
        return 2


def _train(cfg, run: pathlib.Path, resume: bool) -> int:
    import jax
    import jax.numpy as jnp

    import salamander_mjx as sm
    from salamander_mjx import checkpoint, config as C, parallel
    from salamander_mjx.ddpg import networks
    from salamander_mjx.ddpg import train as T

    t_start = time.time()
    phase = {"imports_s": t_start - _T_LAUNCH}  # start-up breakdown, reported on the ready line
    parallel.check_divisible(cfg.train.num_envs)
    (run / "plots").mkdir(parents=True, exist_ok=True)
    ckdir = run / "checkpoints"
    cfg_dict = C.to_dict(cfg)
    if not resume:
        if ckdir.exists() and any(ckdir.iterdir()):
            raise ValueError(f"run directory {run} already has checkpoints: use --resume {run} or another --out")
        (run / "config.yaml").write_text(yaml.safe_dump(cfg_dict, sort_keys=False))

    t0 = time.time()
    fns = T.make_train(cfg)
    phase["env_build_s"] = time.time() - t0
    key = jax.random.PRNGKey(cfg.seed)
    k_pre, k_init = jax.random.split(key)
    chunk_fn = jax.jit(fns.chunk, donate_argnums=0)
    n_chunks = -(-cfg.train.total_env_steps // (cfg.train.num_envs * cfg.train.steps_per_chunk))

    # Trace the chunk first, on an abstract state (shapes only): tracing is Python-bound and ran
    # 2-3x slower while the pre-training's XLA threads held both cores (measured 7.9 s vs 2.9 s).
    t_c = time.time()
    abstract = T.abstract(jax.eval_shape(fns.init, k_init, jax.eval_shape(networks.actor_init, k_init)))
    lowered = chunk_fn.lower(abstract)
    phase["trace_s"] = time.time() - t_c

    # Supervised pre-training (deterministic from the seed; skipped on resume: the checkpoint
    # replaces the whole state). Dispatched without waiting: it runs while the chunk compiles.
    t0 = time.time()
    pre_path = run / "pretrain_loss.json"
    start_chunk = 0
    if resume:
        path = checkpoint.latest(ckdir)
        if path is None:
            raise ValueError(f"--resume {run}: no checkpoint in {ckdir}")
        ts, manifest = checkpoint.load(path, abstract)
        # Both resolved (fields added since the checkpoint take their defaults, which keep the old behaviour).
        saved = sm.config.to_dict(sm.config.from_dict(manifest["config"]))
        if saved != cfg_dict:
            raise ValueError(f"checkpoint {path}: its config differs from {run}/config.yaml: {_config_diff(saved, cfg_dict)}")
        start_chunk = manifest["chunk"]
        ts = jax.tree.map(jnp.asarray, ts)
        _truncate_metrics(run / "metrics.jsonl", start_chunk)
        print(f"resumed {run} at chunk {start_chunk}/{n_chunks}", flush=True)
    if resume and pre_path.is_file():
        losses = np.array(json.loads(pre_path.read_text()))
    else:
        actor, losses = T.pretrain_async(cfg, k_pre)
        if not resume:
            ts = jax.jit(fns.init)(k_init, actor)
    phase["pretrain_dispatch_s"] = time.time() - t0
    t0 = time.time()
    chunk_fn = lowered.compile()  # ahead of time: the compile cost is reported, not hidden
    phase["compile_s"] = time.time() - t0
    t0 = time.time()
    if not resume or not pre_path.is_file():
        losses = np.asarray(losses)  # waits for the pre-training
        pre_path.write_text(json.dumps([float(x) for x in losses]))
        print(f"pre-training: {len(losses)} epochs, MSE {losses[0]:.4f} -> {losses[-1]:.6f}" if len(losses) else
              "pre-training: 0 epochs", flush=True)
    ts = jax.block_until_ready(T.place(ts))
    phase["pretrain_wait_s"] = time.time() - t0
    ready_s = time.time() - _T_LAUNCH
    print(f"ready: train chunk traced and compiled in {phase['trace_s'] + phase['compile_s']:.1f} s, {ready_s:.1f} s after launch "
          f"({', '.join(f'{k} {v:.1f}' for k, v in phase.items())})", flush=True)

    writer = _tensorboard(run)
    metrics_f = open(run / "metrics.jsonl", "a")
    episodes = _episode_log(run)
    first_step_s = None
    chunk = start_chunk
    try:
        while chunk < n_chunks:
            t0 = time.time()
            ts, stats = chunk_fn(T.place(ts))
            stats = jax.tree.map(np.asarray, stats)
            chunk += 1
            if first_step_s is None:
                first_step_s = time.time() - t_start
            wall = time.time() - t0
            row = _summarize(stats, chunk, int(ts.env_steps) * cfg.train.num_envs, int(ts.updates), wall)
            episodes.extend(_finished_episodes(stats, chunk))
            metrics_f.write(json.dumps(row) + "\n")
            metrics_f.flush()
            if writer is not None:
                for k, v in row.items():
                    if isinstance(v, float) and np.isfinite(v):
                        writer.add_scalar(k, v, row["env_steps"])
            print(f"chunk {chunk}/{n_chunks} env_steps {row['env_steps']} updates {row['updates']} "
                  f"reward {row['reward_mean']:+.4f} episodes {row['episodes']} success {row['success_rate']:.2f} "
                  f"q {row['q_mean']:+.3f} drive {row['drive_mean']:.2f} [{row['env_steps_per_s']:.0f} env steps/s]",
                  flush=True)
            if os.environ.get("SALAMANDER_FAULT_AFTER_CHUNK") == str(chunk):
                os.kill(os.getpid(), signal.SIGKILL)  # test hook: die like a preempted job
            if chunk % cfg.train.checkpoint_every == 0 or chunk == n_chunks or _Stop.requested:
                checkpoint.save(ckdir, chunk, ts, cfg_dict, {"env_steps": row["env_steps"]})
                _save_episodes(run, episodes)
            if _Stop.requested:
                print(f"stop requested: saved checkpoint at chunk {chunk}; resume with --resume {run}", flush=True)
                return 0
    finally:
        metrics_f.close()
        if writer is not None:
            writer.close()

    # Evaluation: the trained deterministic policy and the fixed PAPER_GROUND gait.
    # One batched rollout for both (paired starts), the actor's weights as arguments.
    fixed = jnp.asarray(sm.cpg.to_action(sm.cpg.PAPER_GROUND))
    t_eval = time.time()
    ev, base = T.evaluate_many(cfg, fns.env, [(networks.actor_apply, ts.ddpg.actor),
                                              (lambda a, o: jnp.broadcast_to(a, (o.shape[0], 26)), fixed)],
                               cfg.train.eval_episodes)
    eval_s = time.time() - t_eval
    result = {
        "success_rate": ev["success_rate"], "baseline_success_rate": base["success_rate"],
        "eval_episodes": cfg.train.eval_episodes,
        "mean_progress_m": float(np.mean(ev["progress"])), "baseline_mean_progress_m": float(np.mean(base["progress"])),
        "mean_time_to_target_s": float(np.nanmean(ev["time_to_target"])) if ev["reached"].any() else None,
        "outcome": ev["outcome"], "baseline_outcome": base["outcome"],
        "flipped_rate": ev["flipped_rate"], "baseline_flipped_rate": base["flipped_rate"],
        "param_names": list(sm.cpg.PARAM_NAMES),
        "mean_params_ground": _listify(ev["mean_params_ground"]), "mean_params_mud": _listify(ev["mean_params_mud"]),
        "paper_ground": _listify(sm.cpg.PAPER_GROUND), "paper_mud": _listify(sm.cpg.PAPER_MUD),
        "env_steps": int(ts.env_steps) * cfg.train.num_envs, "updates": int(ts.updates),
        "wall_time_s": time.time() - t_start, "time_to_first_chunk_s": first_step_s,
        "ready_s": ready_s, "eval_s": eval_s,
    }
    (run / "eval.json").write_text(json.dumps(result, indent=1))
    _plots(run, losses, episodes, ev, base, cfg)
    print(f"eval: success_rate {result['success_rate']:.2f} (baseline PAPER_GROUND {result['baseline_success_rate']:.2f}) "
          f"over {cfg.train.eval_episodes} episodes, upside down in {result['flipped_rate']:.2f} "
          f"(baseline {result['baseline_flipped_rate']:.2f}); wrote {run}/eval.json", flush=True)
    return 0


def _config_diff(saved: dict, current: dict, prefix: str = "") -> str:
    """The first field that differs: 'ddpg.tau: 0.005 in the checkpoint, 0.01 in config.yaml'."""
    for k in sorted(set(saved) | set(current)):
        a, b = saved.get(k, "<missing>"), current.get(k, "<missing>")
        if isinstance(a, dict) and isinstance(b, dict):
            d = _config_diff(a, b, f"{prefix}{k}.")
            if d:
                return d
        elif a != b:
            return f"{prefix}{k}: {a!r} in the checkpoint, {b!r} in config.yaml"
    return ""


def _listify(a):
    return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, np.float64)]


def _truncate_metrics(path: pathlib.Path, chunk: int) -> None:
    """Drop log rows after `chunk` (they are recomputed after a resume)."""
    if path.is_file():
        rows = [ln for ln in path.read_text().splitlines() if ln.strip() and json.loads(ln)["chunk"] <= chunk]
        path.write_text("".join(r + "\n" for r in rows))
    ep = path.with_name("episodes.json")
    if ep.is_file():
        eps = [e for e in json.loads(ep.read_text()) if e["chunk"] <= chunk]
        ep.write_text(json.dumps(eps))


def _episode_log(run):
    p = run / "episodes.json"
    return json.loads(p.read_text()) if p.is_file() else []


def _save_episodes(run, episodes):
    tmp = run / "episodes.json.tmp"
    tmp.write_text(json.dumps(episodes))
    os.replace(tmp, run / "episodes.json")


def _finished_episodes(stats, chunk):
    out = []
    done = stats["done"]
    for t_idx, e_idx in zip(*np.nonzero(done)):
        out.append({"chunk": chunk, "return": float(stats["return"][t_idx, e_idx]),
                    "qmax": float(stats["qmax"][t_idx, e_idx]), "reached": bool(stats["reached"][t_idx, e_idx]),
                    "progress": float(stats["progress"][t_idx, e_idx])})
    return out


def _summarize(stats, chunk, env_steps, updates, wall):
    done = stats["done"]
    n_ep = int(done.sum())
    upd = stats["updated"]

    def mean_if(k):  # over the steps that updated (and, for the actor loss, trained the actor)
        v = stats[k][upd]
        v = v[np.isfinite(v)]
        return float(v.mean()) if v.size else float("nan")

    return {
        "chunk": chunk, "env_steps": env_steps, "updates": updates, "episodes": n_ep,
        "reward_mean": float(stats["reward"].mean()),
        "episode_return_mean": float(stats["return"][done].mean()) if n_ep else float("nan"),
        "success_rate": float(stats["reached"][done].mean()) if n_ep else float("nan"),
        "q_mean": mean_if("q_mean"), "q_max": mean_if("q_max"),
        "critic_loss": mean_if("critic_loss"), "actor_loss": mean_if("actor_loss"),
        "drive_mean": float(stats["drive"].mean()), "in_mud_fraction": float(stats["in_mud"].mean()),
        "bad_states": int(stats["bad"].sum()),
        "wall_s": wall, "env_steps_per_s": done.size / max(wall, 1e-9),
    }


def _tensorboard(run):
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(run / "tb"))


def _plots(run, losses, episodes, ev, base, cfg):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = run / "plots"
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(np.arange(1, len(losses) + 1), losses)
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalized actions)")
    ax.set_yscale("log")
    ax.set_title("supervised pre-training loss (cf. paper Fig. 9)")
    fig.tight_layout()
    fig.savefig(plots / "pretrain_loss.png", dpi=110)
    plt.close(fig)

    ret = np.array([e["return"] for e in episodes])
    qm = np.array([e["qmax"] for e in episodes])
    for name, y, ylabel, title in (("episode_reward", ret, "total reward", "total reward per episode (cf. Fig. 10)"),
                                   ("episode_max_q", qm, "max Q", "max Q per episode (cf. Fig. 11)")):
        fig, ax = plt.subplots(figsize=(6, 4))
        if len(y):
            ax.plot(y, ".", ms=2, alpha=0.4)
            k = max(1, len(y) // 50)
            ax.plot(np.convolve(y, np.ones(k) / k, mode="valid"), "r-", label=f"running mean ({k})")
            ax.legend()
        ax.set_xlabel("episode (in order of completion)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        fig.tight_layout()
        fig.savefig(plots / f"{name}.png", dpi=110)
        plt.close(fig)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    T = np.arange(ev["trace"]["xy"].shape[0]) * cfg.sim.ctrl_dt
    for i in range(min(8, ev["trace"]["xy"].shape[1])):
        a1.plot(T, ev["trace"]["xy"][:, i, 1], "b-", lw=0.8, label="DDPG" if i == 0 else None)
        a1.plot(T, base["trace"]["xy"][:, i, 1], "k--", lw=0.8, label="PAPER_GROUND" if i == 0 else None)
        a2.plot(T, ev["trace"]["drive"][:, i], "b-", lw=0.8)
    a1.axhline(cfg.terrain.mud_start, color="saddlebrown", ls=":", label="mud starts")
    a1.axhline(cfg.task.target_distance, color="g", ls="--", label="target")
    a1.set_xlabel("time [s]")
    a1.set_ylabel("y [m]")
    a1.set_title("eval progress")
    a1.legend(fontsize=8)
    a2.set_xlabel("time [s]")
    a2.set_ylabel("drive d")
    a2.set_title("drive chosen by the policy")
    fig.tight_layout()
    fig.savefig(plots / "progress.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
