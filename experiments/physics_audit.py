"""Fixed-gait audit of the physics settings: the same gaits on the same starts under each setting.

    python -m experiments.physics_audit [--variants mjx:implicitfast:2,c:euler:2,...]
                                        [--episodes N] [--out FILE] [overrides ...]

Each variant is BACKEND:INTEGRATOR:ITERATIONS (`sim.backend`, `sim.integrator`, `sim.iterations`).
For each, the best fixed switch and PAPER_GROUND run the whole course from the same `--episodes`
starts (the config's seed; no learning), and the success rate with its binomial standard error and
the outcome fractions are printed as a markdown table and written to FILE (default
results/physics_audit.json). A setting that changes the course outcome of fixed gaits changes
what any learner can reach: run this before reading a learning result as a ceiling.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

DEFAULT_VARIANTS = "mjx:implicitfast:2,c:implicitfast:2,c:implicitfast:50,c:euler:2,mjx:euler:2"
POLICIES = ("best_switch", "paper_ground")


def parse_variants(text: str) -> list[tuple[str, str, int]]:
    """'mjx:euler:2,c:implicitfast:50' -> [("mjx", "euler", 2), ...]; ValueError naming the bad one."""
    out = []
    for item in text.split(","):
        parts = item.strip().split(":")
        if len(parts) != 3 or not parts[2].isdigit():
            raise ValueError(
                f"--variants item {item!r} is not BACKEND:INTEGRATOR:ITERATIONS (e.g. mjx:implicitfast:2)"
            )
        out.append((parts[0], parts[1], int(parts[2])))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default=DEFAULT_VARIANTS,
                    help="BACKEND:INTEGRATOR:ITERATIONS, comma-separated")
    ap.add_argument("--episodes", type=int, default=128, help="starts per variant (paired across variants)")
    ap.add_argument("--config", default="default")
    ap.add_argument("--out", default="results/physics_audit.json")
    ap.add_argument("overrides", nargs="*", help="config overrides applied to every variant")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes is {args.episodes}; expected a positive count", file=sys.stderr)
        return 2
    try:
        variants = parse_variants(args.variants)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from experiments._setup import cli_config, set_cpu_devices, setup_jax

    set_cpu_devices(1)  # the C backend has its own threads; MJX on one device keeps the two comparable
    setup_jax()
    cfgs = []
    for backend, integrator, iterations in variants:  # every config is validated before anything runs
        over = [*args.overrides, f"sim.backend={backend}", f"sim.integrator={integrator}",
                f"sim.iterations={iterations}"]
        cfg = cli_config(args.config, over)
        if cfg is None:
            return 2
        cfgs.append(cfg)

    import numpy as np

    import salamander_mjx as sm
    from salamander_mjx import evaluation, policy, rundir

    rows = []
    print("| backend | integrator | iterations | policy | success (s.e.) | left sideways | bad state | "
          "time limit | wall [s] |")
    print("| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    for (backend, integrator, iterations), cfg in zip(variants, cfgs):
        t0 = time.time()
        gaits = [policy.load(p) for p in POLICIES]
        results = evaluation.evaluate(cfg, gaits, args.episodes, env=sm.make_env(cfg))
        wall = time.time() - t0
        for name, r in zip(POLICIES, results):
            p = float(r["success_rate"])
            row = dict(backend=backend, integrator=integrator, iterations=iterations, policy=name,
                       episodes=args.episodes, success_rate=p,
                       success_se=evaluation.binomial_se(p, args.episodes),
                       flipped_rate=float(r["flipped_rate"]),
                       outcome={k: float(v) for k, v in r["outcome"].items()},
                       mean_progress_m=float(np.nanmean(r["progress"])), wall_s=wall)
            rows.append(row)
            o = row["outcome"]
            print(f"| {backend} | {integrator} | {iterations} | {name} | {p:.3f} ({row['success_se']:.3f}) | "
                  f"{o.get('left_side', 0.0):.3f} | {o.get('bad_state', 0.0):.3f} | "
                  f"{o.get('time_limit', 0.0):.3f} | {wall:.0f} |", flush=True)
        rundir.save_json(args.out, {"config": args.config, "overrides": args.overrides, "rows": rows})
    print(f"wrote {pathlib.Path(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
