"""Evaluate a training run again: its latest checkpoint on the run's own eval starts.

    python -m experiments.evaluate RUN_DIR [--episodes N] [--out FILE]
        [--coordinator HOST:PORT --num-processes N --process-id I]

Runs the deterministic actor, the fixed PAPER_GROUND gait, the best fixed switch and the
pre-trained actor the run started from on the same starts (the run's config and seed;
`--episodes` overrides train.eval_episodes), as the training's own evaluation did
(`salamander_mjx.learners.ddpg.trainer.reevaluate`). Writes FILE (default RUN_DIR/reeval.json), prints the
success rates with their standard errors and, with the run's own episode count, whether the
figures equal its eval.json. Over several processes (docs/scale-out.md) the episodes are
sharded over every process's devices and process 0 writes and prints.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

COMPARED = (
    "success_rate",
    "baseline_success_rate",
    "oracle_success_rate",
    "mean_progress_m",
    "outcome",
    "flipped_rate",
    "mean_params_ground",
    "mean_params_mud",
    "policies",
)
"""The eval.json fields a re-evaluation reproduces (the training's timings are not among them)."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="a training run directory")
    ap.add_argument("--episodes", type=int, default=None, help="eval episodes (default: the run's)")
    ap.add_argument("--out", default=None, help="where to write the result (default RUN/reeval.json)")
    from experiments._setup import add_distributed_args, distributed, is_writer, set_cpu_devices, setup_jax

    add_distributed_args(ap)
    args = ap.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        print(f"error: --episodes is {args.episodes}; expected a positive count", file=sys.stderr)
        return 2
    set_cpu_devices()
    if not distributed(args):
        return 2
    setup_jax()
    import salamander_mjx as sm
    from salamander_mjx import rundir

    import jax

    try:
        result = sm.trainer.reevaluate(args.run, args.episodes)
    except (jax.errors.JaxRuntimeError, ValueError) as e:
        from experiments._setup import peer_failed, peer_failure

        if peer_failure(e):  # over several processes: another one died
            peer_failed(e, "nothing written")
        if not isinstance(e, ValueError):
            raise
        print(f"error: {e}", file=sys.stderr)  # not a run directory, no checkpoint, a bad config
        return 2
    if not is_writer():
        return 0
    out = pathlib.Path(args.out) if args.out else pathlib.Path(args.run) / "reeval.json"
    rundir.save_json(out, result)
    n = result["eval_episodes"]
    print(
        f"{n} episodes: policy {result['success_rate']:.3f} +- {result['success_se']:.3f}, PAPER_GROUND "
        f"{result['baseline_success_rate']:.3f}, best fixed switch {result['oracle_success_rate']:.3f}, "
        f"pre-trained actor {result['pretrained_success_rate']:.3f}; "
        f"wrote {out}"
    )
    saved = rundir.RunDir(args.run).eval()
    if saved is not None and saved.get("eval_episodes") == n:
        fresh = rundir.load_json(out)
        # a run trained before eval.json reported the pre-trained actor is compared on what it holds
        fresh["policies"] = {k: v for k, v in fresh["policies"].items() if k in saved.get("policies", {})}
        keys = COMPARED + tuple(k for k in saved if k.startswith("mean_params_") and k not in COMPARED)
        same = all(saved.get(k) == fresh.get(k) for k in keys)
        print(f"eval.json: {'identical figures' if same else 'DIFFERENT figures'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
