"""Train DDPG salamanders to cross firm ground into mud (supervised pre-training, then DDPG).

    python -m experiments.train [--config NAME] [--out DIR] [--resume DIR] [--no-progress] [key=value ...]
    python -m experiments.train --seeds 0,1,2 [--config NAME] [--out DIR] [key=value ...]
    python -m experiments.train --learner NAME [--config NAME] [--out DIR] [key=value ...]

Writes a run directory (salamander_mjx/rundir.py): config.yaml, metrics.jsonl, episodes.json,
TensorBoard events (tb/), checkpoints/, plots/*.png and eval.json. SIGTERM or Ctrl-C saves a
checkpoint and exits cleanly; `--resume DIR` continues a run from its latest checkpoint (bitwise
identical to an uninterrupted run). The loop itself is `salamander_mjx.learners.ddpg.trainer.train`.
--seeds trains one run per seed into <out>/seed-<s>/ and writes <out>/summary.json (mean, spread
and each seed's eval) and summary.png; re-running the same command reuses finished seeds and
resumes a stopped one (`salamander_mjx.learners.ddpg.trainer.train_seeds`).
--learner NAME trains another registered learner on the config's budget and evaluates it as
DDPG's runs are (`salamander_mjx.learners.train_and_evaluate`).
--coordinator HOST:PORT --num-processes N --process-id I (or SALAMANDER_COORDINATOR, ...): one run
over N processes or hosts (docs/scale-out.md): the env batch is sharded over every process's
devices, process 0 writes the run directory and logs; --out is then required.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="default", help="default, a preset in configs/ or a YAML path")
    ap.add_argument("--out", default=None, help="run directory (default runs/<config>-<time>)")
    ap.add_argument("--resume", default=None, help="continue the run in this directory")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--seeds", default=None, help="comma-separated seeds: one run each, and a summary")
    ap.add_argument("--learner", default="ddpg", help="a registered learner (salamander_mjx.learners)")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. ddpg.tau=0.005 ddpg.actor_lr=1e-4")
    from experiments._setup import add_distributed_args, distributed, set_cpu_devices, setup_jax

    add_distributed_args(ap)
    args = ap.parse_args(argv)
    set_cpu_devices()
    if not distributed(args):
        return 2
    setup_jax()
    import jax

    import salamander_mjx as sm

    if jax.process_count() > 1:  # every process must name the same run; only DDPG's loop is global
        if args.out is None and args.resume is None:
            print("error: --out: needed over several processes (each names the same run directory)",
                  file=sys.stderr)
            return 2
        if args.learner != "ddpg":
            print(f"error: --learner {args.learner}: one process only (over several processes: ddpg)",
                  file=sys.stderr)
            return 2
    try:
        if args.learner != "ddpg":  # an unknown name is refused (ValueError) before anything computes
            if args.seeds is not None or args.resume:
                raise sm.ConfigError(f"--learner {args.learner}: one seed per command, no --resume")
            stem = f"{args.learner}-{pathlib.Path(args.config).stem}"
            out = args.out or f"runs/{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
            result = sm.learners.train_and_evaluate(
                args.learner, sm.load_config(args.config, args.overrides), out, progress=not args.no_progress
            )
        elif args.seeds is not None:
            if args.resume:
                raise sm.ConfigError("--seeds: not with --resume (re-run the --seeds command to resume)")
            try:
                seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
            except ValueError:
                raise sm.ConfigError(
                    f"--seeds: {args.seeds!r}: expected comma-separated integers, e.g. 0,1,2"
                ) from None
            cfg = sm.load_config(args.config, args.overrides)
            out = args.out or f"runs/{pathlib.Path(args.config).stem}-seeds-{time.strftime('%Y%m%d-%H%M%S')}"
            result = sm.trainer.train_seeds(cfg, out, seeds, progress=not args.no_progress)
        elif args.resume:
            if args.overrides:
                raise sm.ConfigError("--resume: overrides are not allowed (the run's config.yaml is used)")
            result = sm.trainer.train(None, args.resume, resume=True, progress=not args.no_progress)
        else:
            cfg = sm.load_config(args.config, args.overrides)
            out = args.out or f"runs/{pathlib.Path(args.config).stem}-{time.strftime('%Y%m%d-%H%M%S')}"
            result = sm.trainer.train(cfg, out, progress=not args.no_progress)
    except (jax.errors.JaxRuntimeError, ValueError) as e:
        from experiments._setup import peer_failed, peer_failure

        if peer_failure(e):  # over several processes: another one died
            from salamander_mjx.rundir import RunDir

            run = args.resume or args.out
            latest = RunDir(run).latest_checkpoint() if run else None
            peer_failed(e, f"checkpoint {latest} intact; resume with --resume {run}" if latest else "")
        if not isinstance(e, ValueError):
            raise
        print(f"error: {e}", file=sys.stderr)  # ConfigError, an incompatible or corrupt checkpoint, bad sizes
        return 2
    del result  # eval.json holds it; None when a signal stopped the run (a checkpoint was saved)
    return 0


if __name__ == "__main__":
    sys.exit(main())
