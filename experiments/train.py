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
--coordinator HOST:PORT --num-processes N --process-id I: one run over N processes or hosts, the
env batch sharded over all their devices, process 0 writing (docs/scale-out.md; --out required).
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
    from experiments import _setup

    _setup.add_distributed_args(ap)
    args = ap.parse_args(argv)
    if not _setup.start(args):
        return 2
    import jax

    import salamander_mjx as sm

    try:
        _setup.check_processes(args.out or args.resume, args.learner == "ddpg")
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
            seeds = _setup.parse_seeds(args.seeds)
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
    except (jax.errors.JaxRuntimeError, ValueError) as e:  # ValueError: ConfigError, a bad checkpoint
        return _setup.command_error(e, args.resume or args.out)
    del result  # eval.json holds it; None when a signal stopped the run (a checkpoint was saved)
    return 0


if __name__ == "__main__":
    sys.exit(main())
