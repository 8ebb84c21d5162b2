"""The DDPG training run: supervised pre-training, DDPG chunks, logs, checkpoints, evaluation, plots.

    from salamander_mjx.learners.ddpg import trainer
    result = trainer.train(sm.load_config("smoke"), "runs/my-smoke")   # eval.json as a dict
    trainer.train(None, "runs/my-smoke", resume=True)                 # continue a stopped run

This is the impure outer loop around the pure, jitted chunks of `learners.ddpg.train.make_train`:
a tqdm progress bar over env steps, one `metrics.jsonl` row per chunk, checkpoints every
`train.checkpoint_every` chunks, SIGTERM / Ctrl-C handled (checkpoint at the end of the running
chunk, then return), and the final evaluation of the policy against the fixed Table 1 ground gait
on paired starts (`training.final_evaluation`). Resuming continues bitwise identically to an
uninterrupted run. Everything is written through `rundir.RunDir`. `python -m experiments.train`
is argument parsing plus this call.
"""

from __future__ import annotations

import os
import pathlib
import signal
import time

import numpy as np

from salamander_mjx import config as C
from salamander_mjx.rundir import RunDir
from salamander_mjx.training import (
    StopFlag,
    config_diff,
    eval_report,
    final_evaluation,
    progress_bar,
    seeds_summary,
    tensorboard,
)

FAULT_ENV = "SALAMANDER_FAULT_AFTER_CHUNK"
"""Test hook: the process kills itself (SIGKILL) right after this chunk, like a preempted job."""


def summarize(stats: dict, chunk: int, env_steps: int, updates: int, wall: float) -> dict:
    """One metrics.jsonl row from a chunk's stats (each [steps, num_envs] or [steps])."""
    done = stats["done"]
    n_ep = int(done.sum())
    upd = stats["updated"]
    probes = stats["probe_end"] & ~stats["bad"]  # critic probes that closed on a finite step
    pq, pg = stats["probe_q"][probes], stats["probe_return"][probes]

    def mean_if(k):  # over the steps that updated (and, for the actor loss, trained the actor)
        v = stats[k][upd]
        v = v[np.isfinite(v)]
        return float(v.mean()) if v.size else float("nan")

    return {
        "chunk": chunk,
        "env_steps": env_steps,
        "updates": updates,
        "episodes": n_ep,
        "reward_mean": float(stats["reward"].mean()),
        "reward_max": float(stats["reward"].max()),
        "reward_min": float(stats["reward"].min()),
        "episode_return_mean": float(stats["return"][done].mean()) if n_ep else float("nan"),
        "success_rate": float(stats["reached"][done].mean()) if n_ep else float("nan"),
        "q_mean": mean_if("q_mean"),
        "q_max": mean_if("q_max"),
        # the critic where its probes started against what the envs then collected (`critic_health`)
        "critic_probes": int(probes.sum()),
        "probe_q_mean": float(pq.mean()) if pq.size else float("nan"),
        "probe_return_mean": float(pg.mean()) if pg.size else float("nan"),
        "probe_error_sq_mean": float(((pq - pg) ** 2).mean()) if pq.size else float("nan"),
        "critic_loss": mean_if("critic_loss"),
        "actor_loss": mean_if("actor_loss"),
        "drive_mean": float(stats["env/drive"].mean()),
        "in_mud_fraction": float(stats["env/in_mud"].mean()),
        "bad_states": int(stats["bad"].sum()),
        "wall_s": wall,
        "env_steps_per_s": done.size / max(wall, 1e-9),
    }


PROBES_TO_JUDGE = 16
"""Closed critic probes the over-estimation check pools (the latest chunks' probes, at least this
many) before it judges: one probe's return is noisy (the paper's single env closes one probe per
300 steps, and its eq. (11) rewards swing by +-2 m/s); 512 envs close 512 at once."""


def _pooled_probes(rows: list[dict]) -> tuple[float, float, float, int]:
    """(mean probe Q, mean error Q - return, its standard error, probes) over the latest rows
    holding at least PROBES_TO_JUDGE closed probes; NaN with fewer in the whole run."""
    n, q, err, sq = 0, 0.0, 0.0, 0.0
    for r in reversed(rows):
        k = r.get("critic_probes", 0) or 0
        if k:
            q += k * r["probe_q_mean"]
            err += k * (r["probe_q_mean"] - r["probe_return_mean"])
            sq += k * r["probe_error_sq_mean"]
            n += k
        if n >= PROBES_TO_JUDGE:
            mean = err / n
            var = max(sq / n - mean**2, 0.0)
            return q / n, mean, float(np.sqrt(var / n)), n
    return float("nan"), float("nan"), float("nan"), n


def critic_health(rows: list[dict], gamma: float) -> dict:
    """Whether the critic is diverging, from the metrics rows so far (the last is the current
    chunk). Two checks, either flags it:
    - bound: no discounted return can exceed max r / (1 - gamma) or fall below min r / (1 - gamma),
      with r every reward collected so far [m/s], so a batch-mean Q outside [q_low, q_high] is not a
      learned value (issue 31's v2 collapse: mean Q 0.5 -> 8.5 with rewards < 0.3 m/s);
    - probes: the latest critic probes (`learners.ddpg.train._episode_step`: the critic's Q at a
      step against the discounted return the env collected over the next ~3 / (1 - gamma) steps;
      at least PROBES_TO_JUDGE of them, pooled over the latest chunks) say the critic
      over-estimates (`critic_error` = mean probe Q - mean probe return, in return units) by more
      than `critic_tolerance`: half its own mean estimate there, at least the spread of single
      rewards so far (max r - min r), and at least 3 standard errors of the pooled mean. The
      critic's values are then mostly not backed by what the policy collects. This catches a
      critic that inflates inside the bound, which at gamma 0.99 is 100 x the largest reward (the
      paper's settings on v3: mean Q 0.9 -> 16 with rewards ~0 and a bound of 207).
      Under-estimation is left to the bound: a critic that is still learning starts below the
      returns.
    Returns {q_high, q_low, critic_error, critic_tolerance, critic_diverging} (NaN and False where
    there is no update or too few closed probes yet)."""
    nan = float("nan")

    def extreme(f, key):
        vals = [v for v in (r.get(key, nan) for r in rows) if np.isfinite(v)]
        return f(vals) if vals else nan

    r_hi, r_lo = extreme(max, "reward_max"), extreme(min, "reward_min")
    horizon = 1.0 / (1.0 - gamma)
    q_high, q_low = r_hi * horizon, r_lo * horizon
    last = rows[-1] if rows else {}
    q = last.get("q_mean", nan)
    out_of_bound = bool(np.isfinite(q) and np.isfinite(q_high) and (q > q_high or q < q_low))
    probe_q, error, se, _ = _pooled_probes(rows)
    tolerance = max(0.5 * abs(probe_q), r_hi - r_lo, 3.0 * se) if np.isfinite(probe_q) else nan
    over = bool(np.isfinite(error) and np.isfinite(tolerance) and error > tolerance)
    return {
        "q_high": q_high,
        "q_low": q_low,
        "critic_error": error,
        "critic_tolerance": tolerance,
        "critic_diverging": out_of_bound or over,
    }


def finished_episodes(stats: dict, chunk: int) -> list[dict]:
    """The episodes that ended in this chunk, in order: return, qmax, reached, progress [m]."""
    out = []
    for t_idx, e_idx in zip(*np.nonzero(stats["done"])):
        out.append(
            {
                "chunk": chunk,
                "return": float(stats["return"][t_idx, e_idx]),
                "qmax": float(stats["qmax"][t_idx, e_idx]),
                "reached": bool(stats["reached"][t_idx, e_idx]),
                "progress": float(stats["env/progress"][t_idx, e_idx]),
            }
        )
    return out


def train(
    cfg: C.Config | None, out_dir, resume: bool = False, progress: bool = True, log=print
) -> dict | None:
    """Run (or resume) a training run in `out_dir`; returns the eval.json dict, or None when a
    SIGTERM / Ctrl-C stopped it (a checkpoint was saved; resume with resume=True).

    Args:
      cfg: the config (None with resume: the run's config.yaml).
      out_dir: the run directory (created; must hold no checkpoints unless resuming).
      resume: continue from the latest checkpoint (bitwise identical to an uninterrupted run).
      progress: show a tqdm progress bar over env steps (stderr).
      log: where the one-line messages go (pre-training, ready, stop, eval).
    Raises:
      ConfigError: a bad config, or a resume whose config differs from the run's.
      ValueError: an incompatible or corrupt checkpoint, num_envs not divisible by the devices.
    """
    from salamander_mjx import runtime

    t_launch = time.time()
    writer = runtime.is_writer()  # over several processes, process 0 writes, logs and plots
    run = RunDir(out_dir, writes=writer)
    if not writer:
        progress, log = False, _silent
    if resume:
        saved = C.from_dict(run.config())
        if cfg is not None and C.core_dict(cfg) != C.core_dict(saved):
            raise C.ConfigError(
                f"resume {run.path}: the given config differs from the run's: "
                f"{config_diff(C.core_dict(saved), C.core_dict(cfg))}"
            )
        cfg = saved
    elif cfg is None:
        raise C.ConfigError("train: a config is needed to start a run (cfg=None only with resume=True)")
    with StopFlag() as stop:
        return _train(cfg, run, resume, progress, log, stop, t_launch)


def _silent(*args, **kwargs) -> None:  # noqa: ARG001
    """The log of a process that does not write (`runtime.is_writer`)."""


def _train(cfg, run: RunDir, resume: bool, progress: bool, log, stop: StopFlag, t_launch: float):
    import jax
    import jax.numpy as jnp

    from salamander_mjx import parallel, plots, rollout
    from salamander_mjx.learners.ddpg import networks
    from salamander_mjx.learners.ddpg import train as T

    phase = {}
    cfg_dict = C.to_dict(cfg)
    if not resume:
        run.create(cfg_dict)
    t0 = time.time()
    env = rollout.env_for(cfg)
    fns = T.make_train(cfg, env)
    phase["env_build_s"] = time.time() - t0
    k_pre, k_init = jax.random.split(jax.random.PRNGKey(cfg.seed))
    chunk_fn = jax.jit(fns.chunk, donate_argnums=0)
    n_chunks = -(-cfg.train.total_env_steps // (cfg.train.num_envs * cfg.train.steps_per_chunk))

    # The train state's shapes, then (on resume) the checkpoint read and checked against them and
    # the config, before any tracing: a corrupt or incompatible checkpoint is refused in seconds.
    t0 = time.time()
    actor_shape = jax.eval_shape(
        lambda k: networks.actor_init(k, env.observation_size, env.action_size), k_init
    )
    abstract = T.abstract(jax.eval_shape(fns.init, k_init, actor_shape), env.backend)
    start_chunk = 0
    if resume:
        path = run.latest_checkpoint()
        if path is None:
            raise ValueError(f"resume {run.path}: no checkpoint in {run.checkpoints}")
        from salamander_mjx import checkpoint

        ts, manifest = checkpoint.load(path, abstract)
        saved = C.to_dict(C.from_dict(manifest["config"]))
        if saved != cfg_dict:
            raise ValueError(
                f"checkpoint {path}: its config differs from {run.path}/config.yaml: "
                f"{config_diff(saved, cfg_dict)}"
            )
        start_chunk = manifest["chunk"]
    # Trace the chunk first, on the abstract state: tracing is Python-bound and ran 2-3x slower
    # while the pre-training's XLA threads held both cores (measured 7.9 s vs 2.9 s).
    lowered = chunk_fn.lower(abstract)
    phase["trace_s"] = time.time() - t0

    # Supervised pre-training (deterministic from the seed; skipped on resume: the checkpoint
    # replaces the whole state). Dispatched without waiting: it runs while the chunk compiles.
    t0 = time.time()
    losses = run.pretrain_loss() if resume else None
    if resume:
        ts = jax.tree.map(jnp.asarray, ts)
        run.truncate(start_chunk)
        log(f"resumed {run.path} at chunk {start_chunk}/{n_chunks}")
    if losses is None:
        actor, losses = T.pretrain(cfg, env, k_pre)
        if not resume:
            ts = jax.jit(fns.init)(k_init, actor)
    phase["pretrain_dispatch_s"] = time.time() - t0
    t0 = time.time()
    chunk_fn = lowered.compile()  # ahead of time: the compile cost is reported, not hidden
    phase["compile_s"] = time.time() - t0
    t0 = time.time()
    losses = np.asarray(losses)  # waits for the pre-training
    if run.pretrain_loss() is None:
        run.save_pretrain_loss(losses)
        log(
            f"pre-training: {len(losses)} epochs, MSE {losses[0]:.4f} -> {losses[-1]:.6f}"
            if len(losses)
            else "pre-training: 0 epochs"
        )
    ts = jax.block_until_ready(T.place(ts, env.backend))
    phase["pretrain_wait_s"] = time.time() - t0
    parallel.barrier(f"train-ready-{run.path.name}-{start_chunk}")  # several processes: start together
    ready_s = time.time() - t_launch
    run.save_startup(
        {"ready_s": ready_s, "train_chunk_compile_s": phase["trace_s"] + phase["compile_s"], **phase}
    )
    log(
        f"ready: train chunk traced and compiled in {phase['trace_s'] + phase['compile_s']:.1f} s, "
        f"{ready_s:.1f} s "
        f"after the call ({', '.join(f'{k} {v:.1f}' for k, v in phase.items())})"
    )

    writer = tensorboard(run) if run.writes else None
    # Over several processes a result spread over them is gathered to every process's host
    # (`parallel.to_host`, a collective); in one process the leaves are read as they are.
    many = jax.process_count() > 1
    host = (lambda tree: jax.tree.map(parallel.to_host, tree)) if many else (lambda tree: tree)
    episodes = run.episodes()
    prev = run.metrics()
    rows_so_far = list(prev) if resume else []  # critic_health's reward range covers the whole run
    warned_divergence = any(r.get("critic_diverging") for r in rows_so_far)
    elapsed0 = prev[-1].get("elapsed_s", 0.0) if (resume and prev) else 0.0
    t_loop = t_launch  # elapsed_s: wall time since the launch (plus the run's time before a resume)
    steps_per_chunk = cfg.train.num_envs * cfg.train.steps_per_chunk
    bar = progress_bar(progress, cfg.train.total_env_steps, start_chunk * steps_per_chunk)
    env_steps, updates = (int(x) for x in host((ts.env_steps, ts.updates)))
    first_step_s = None
    chunk = start_chunk
    try:
        while chunk < n_chunks:
            t0 = time.time()
            ts, stats = chunk_fn(T.place(ts, env.backend))
            stats = jax.tree.map(np.asarray, host(stats))
            chunk += 1
            if first_step_s is None:
                first_step_s = time.time() - t_launch
            env_steps, updates = (int(x) for x in host((ts.env_steps, ts.updates)))
            row = summarize(stats, chunk, env_steps * cfg.train.num_envs, updates, time.time() - t0)
            row["elapsed_s"] = elapsed0 + time.time() - t_loop
            rows_so_far.append(row)
            row.update(critic_health(rows_so_far, cfg.ddpg.gamma))
            if row["critic_diverging"] and not warned_divergence:
                warned_divergence = True
                log(
                    f"warning: the critic is diverging at chunk {chunk}: mean Q {row['q_mean']:+.2f} "
                    f"(the rewards allow [{row['q_low']:+.2f}, {row['q_high']:+.2f}]); its probes "
                    f"over-estimate the returns collected by {row['critic_error']:+.2f} (tolerated: "
                    f"{row['critic_tolerance']:.2f}; metrics.jsonl: critic_diverging)"
                )
            row.update(_curve_point(cfg, env, host(ts.ddpg.actor), chunk, n_chunks))
            episodes.extend(finished_episodes(stats, chunk))
            run.append_metrics(row)
            if writer is not None:
                for k, v in row.items():
                    if isinstance(v, float) and np.isfinite(v):
                        writer.add_scalar(k, v, row["env_steps"])
            if bar is not None:
                bar.update(
                    row["env_steps"],
                    f"reward {row['reward_mean']:+.3f} success {row['success_rate']:.2f} "
                    f"q {row['q_mean']:+.2f}{' DIVERGING' if row['critic_diverging'] else ''} "
                    f"{row['env_steps_per_s']:.0f} steps/s",
                )
            if os.environ.get(FAULT_ENV) == str(chunk):
                os.kill(os.getpid(), signal.SIGKILL)
            stopping = parallel.any_process(stop.requested)  # every process stops at the same chunk
            if chunk % cfg.train.checkpoint_every == 0 or chunk == n_chunks or stopping:
                run.save_checkpoint(chunk, host(ts), cfg_dict, {"env_steps": row["env_steps"]})
                run.save_episodes(episodes)
            if stopping:
                log(f"stop requested: saved checkpoint at chunk {chunk}; resume with --resume {run.path}")
                return None
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()

    t_eval = time.time()
    actor, anchor = host((ts.ddpg.actor, ts.ddpg.anchor))
    ev, base, oracle, pre = final_evaluation(cfg, actor, env, pretrained=anchor)
    eval_s = time.time() - t_eval
    result = eval_report(
        cfg,
        ev,
        base,
        oracle=oracle,
        pretrained=pre,
        extra={
            "env_steps": env_steps * cfg.train.num_envs,
            "updates": updates,
            "wall_time_s": time.time() - t_launch,
            "time_to_first_chunk_s": first_step_s,
            "ready_s": ready_s,
            "eval_s": eval_s,
            # chunks whose mean Q left the range the rewards allow (`critic_health`); null: none
            "critic_diverging_chunks": [r["chunk"] for r in run.metrics() if r.get("critic_diverging")]
            or None,
        },
    )
    run.save_eval(result)
    if run.writes:
        plots.save_training_figures(run.plots, losses, episodes, ev, base, cfg, metrics=run.metrics())
    log(
        f"eval: success_rate {result['success_rate']:.2f} "
        f"+- {result['success_se']:.2f} (PAPER_GROUND {result['baseline_success_rate']:.2f}, best fixed "
        f"switch {result['oracle_success_rate']:.2f}, "
        f"pre-trained actor {result['pretrained_success_rate']:.2f}) "
        f"over {cfg.train.eval_episodes} episodes, upside down in {result['flipped_rate']:.2f} "
        f"(baseline {result['baseline_flipped_rate']:.2f}); wrote {run.path}/eval.json"
    )
    return result


def reevaluate(run_dir, episodes: int | None = None) -> dict:
    """Evaluate a run's latest checkpoint again, as its training did (`final_evaluation`, the run's
    config and seed; `episodes` overrides `train.eval_episodes`). Returns the eval.json-style dict
    (without the training's timings); with the run's own episode count its figures equal eval.json's."""
    from salamander_mjx import rundir

    run = RunDir(run_dir)
    data = run.config()
    if episodes is not None:
        data = {**data, "train": {**data["train"], "eval_episodes": int(episodes)}}
    cfg = C.from_dict(data)
    ev, base, oracle, pre = final_evaluation(
        cfg, rundir.load_actor(run.path), pretrained=rundir.load_actor(run.path, "anchor")
    )
    return eval_report(cfg, ev, base, oracle=oracle, pretrained=pre, extra={})


def _curve_point(cfg: C.Config, env, actor, chunk: int, n_chunks: int) -> dict:
    """The learning curve's small evaluation after `chunk` (every `train.curve_every` chunks and
    after the last; NaN otherwise): the deterministic actor on the first `train.curve_episodes`
    eval starts (the same every time). Reads the weights only; the training state is unchanged."""
    from salamander_mjx import evaluation, policy

    every = cfg.train.curve_every
    if not every or (chunk % every and chunk != n_chunks):
        return {
            "curve_success_rate": float("nan"),
            "curve_success_se": float("nan"),
            "curve_progress_m": float("nan"),
            "curve_s": float("nan"),
        }
    t0 = time.time()
    n = cfg.train.curve_episodes
    cv = evaluation.evaluate(cfg, policy.actor(actor), n, env=env)
    return {
        "curve_success_rate": cv["success_rate"],
        "curve_success_se": evaluation.binomial_se(cv["success_rate"], n),
        "curve_progress_m": float(np.mean(cv["progress"])),
        "curve_s": time.time() - t0,
    }


def check_run(cfg: C.Config, path) -> None:
    """Refuse (ValueError) a run in `path` whose config differs from `cfg` other than its seed
    (nothing there: fine). Fields added since the run was made take their defaults, as on resume."""
    run = RunDir(path)
    if not run.is_run():
        return
    want = C.core_dict(cfg)  # the other learners' sections (adapt, brax) do not change a DDPG run
    have = {**C.core_dict(C.from_dict(run.config())), "seed": want["seed"]}
    d = config_diff(have, want)
    if d:
        d = d.replace("in the checkpoint", "in the run").replace("in config.yaml", "asked for")
        raise ValueError(
            f"{run.path}: its config differs from the one asked for ({d}); "
            "pass another --runs or the same overrides"
        )


def train_seed(cfg: C.Config, path, progress: bool = True, log=print) -> dict | None:
    """Train `cfg` (its seed) into run directory `path`: a finished run (eval.json) is reused, a
    stopped one resumed from its checkpoint. Returns its eval.json, or None when a SIGTERM / Ctrl-C
    stopped it (its checkpoint saved)."""
    path = pathlib.Path(path)
    run = RunDir(path)
    if run.eval() is not None:
        log(f"seed {cfg.seed}: finished run in {path}, reused")
        return run.eval()
    resume = run.latest_checkpoint() is not None
    log(f"seed {cfg.seed}: {'resuming' if resume else 'training'} {path}")
    return train(None if resume else cfg, path, resume=resume, progress=progress, log=log)


def train_seeds(cfg: C.Config, out_dir, seeds, progress: bool = True, log=print) -> dict | None:
    """Train `cfg` once per seed into `out_dir/seed-<s>/` (one after the other, in this process)
    and write `out_dir/summary.json` (`seeds_summary`) and `out_dir/summary.png`.

    A seed whose run already finished (eval.json) is reused, a stopped one is resumed, so the
    command can be re-run after an interruption. Returns the summary, or None when a SIGTERM /
    Ctrl-C stopped a run (its checkpoint saved)."""
    from salamander_mjx import plots, rundir

    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise C.ConfigError(f"seeds: {seeds}: expected distinct integer seeds, at least one")
    configs = {s: C.from_dict({**C.to_dict(cfg), "seed": s}) for s in seeds}  # validates each seed
    out = pathlib.Path(out_dir)
    evals = {}
    for s in seeds:
        result = train_seed(configs[s], out / f"seed-{s}", progress=progress, log=log)
        if result is None:
            return None
        evals[s] = result
    summary = seeds_summary(evals)
    from salamander_mjx import runtime

    if runtime.is_writer():
        rundir.save_json(out / "summary.json", summary)
        plots.save({"summary.png": plots.seeds_success(summary)}, out)
    sr = summary["success_rate"]
    log(
        f"{len(seeds)} seeds: success_rate mean {sr['mean']:.2f} (min {sr['min']:.2f}, max {sr['max']:.2f}); "
        f"PAPER_GROUND {summary['baseline_success_rate']['mean']:.2f}; wrote {out}/summary.json, summary.png"
    )
    return summary
