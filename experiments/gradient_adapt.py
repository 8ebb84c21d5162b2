"""Gradient-based adaptation of the mud gait through MJX, from PAPER_GROUND, evaluated like the policies.

    python -m experiments.gradient_adapt [--seeds 0,1,2] [--iterations N] [--horizon S] [--starts K]
                                         [--lr LR] [--mud-start M] [--episodes N] [--out DIR]
                                         [--config NAME] [key=value ...]

For each seed, Adam ascends the mean progress over --horizon seconds from --starts fresh random
starts per iteration, with PAPER_GROUND on firm ground and the candidate gait in mud beginning
--mud-start m ahead (`salamander_mjx.adaptation`), in the differentiable physics (sim.iterations=1,
sim.cone=pyramidal, 0.1 s control steps; overrides win). The adapted gait is then evaluated on the
course in the config's own physics, as a terrain switch (PAPER_GROUND on ground, the adapted gait
in mud), beside PAPER_GROUND, the Table 1 switch and the best fixed switch on the same --episodes
starts (`evaluation.evaluate`). Writes <out>/gradient_adapt.json (each seed's history, gait and
outcome rows) and gradient_adapt.png (progress and drive per iteration, success per seed).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

from experiments._setup import cli_config, set_cpu_devices, setup_jax



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="default")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (the starts of each run)")
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--horizon", type=float, default=6.0, help="rollout per start [s]")
    ap.add_argument("--starts", type=int, default=8, help="random starts per iteration")
    ap.add_argument("--lr", type=float, default=0.05, help="Adam step size on z (action = tanh z)")
    ap.add_argument("--mud-start", type=float, default=0.6, help="mud start past the start line [m]")
    ap.add_argument("--episodes", type=int, default=128, help="evaluation episodes per gait")
    ap.add_argument("--out", default="results/gradient_adapt")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. terrain.mud_friction=0.5")
    args = ap.parse_args(argv)
    try:
        seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--seeds is {args.seeds!r}; expected comma-separated integers, e.g. 0,1,2")
    if not seeds:
        ap.error("--seeds: at least one seed")
    if args.episodes < 1:
        ap.error(f"--episodes is {args.episodes}; expected a positive count")
    set_cpu_devices()
    setup_jax()
    from salamander_mjx.config import DIFFERENTIABLE  # the differentiable mode's overrides
    cfg = cli_config(args.config, args.overrides)
    grad_cfg = cli_config(args.config, [*DIFFERENTIABLE, *args.overrides])
    if cfg is None or grad_cfg is None:
        return 2
    from salamander_mjx import adaptation, cpg, evaluation, plots, policy, report, rundir

    try:
        acfg = adaptation.AdaptConfig(
            iterations=args.iterations,
            lr=args.lr,
            horizon_s=args.horizon,
            starts=args.starts,
            mud_start=args.mud_start,
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = {}
    for s in seeds:
        print(f"seed {s}: adapting ({acfg})")
        res = adaptation.adapt(grad_cfg, acfg, seed=s)
        pols = [policy.by_terrain(cpg.PAPER_GROUND, res["mud_params"], "gradient-adapted switch")]
        row = report.row("gradient", evaluation.evaluate(cfg, pols, args.episodes))
        runs[s] = {**res, "row": row}
        rundir.save_json(out / "gradient_adapt.json", {"seeds": seeds, "adapt": vars(args), "runs": runs})
        print(
            f"seed {s}: drive in mud {res['mud_params'][cpg.PARAM_NAMES.index('drive')]:.3f}, "
            f"success {row['success']:.3f} +- {row['success_se']:.3f} ({args.episodes} episodes)"
        )
    fixed = report.outcomes(cfg, [], args.episodes, ("paper_ground", "paper_switch", "best_switch"))
    result = {
        "seeds": seeds,
        "adapt": vars(args),
        "runs": runs,
        "fixed": fixed,
        "wall_s": time.perf_counter() - t0,
    }
    rundir.save_json(out / "gradient_adapt.json", result)
    plots.save({"gradient_adapt.png": plots.gradient_adapt(result)}, out)
    for r in fixed:
        print(f"{r['label']}: success {r['success']:.3f} +- {r['success_se']:.3f}")
    print(f"wrote {out}/gradient_adapt.json, gradient_adapt.png in {result['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
