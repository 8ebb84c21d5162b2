"""Gradient-based adaptation of the mud gait through MJX, from PAPER_GROUND, evaluated like the policies.

    python -m experiments.gradient_adapt [--seeds 0,1,2] [--episodes N] [--out DIR] [--config NAME]
                                         [adapt.iterations=N adapt.horizon_s=S ... key=value ...]

For each seed, Adam ascends the mean progress over adapt.horizon_s seconds from adapt.starts fresh
random starts per iteration, with PAPER_GROUND on firm ground and the candidate gait in mud
beginning adapt.mud_start m ahead (`salamander_mjx.adaptation`; the settings are the config's
`adapt` section, `config.AdaptConfig`), in the differentiable physics (sim.iterations=1,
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
    ap.add_argument("--episodes", type=int, default=128, help="evaluation episodes per gait")
    ap.add_argument("--out", default="results/gradient_adapt")
    ap.add_argument(
        "overrides", nargs="*", help="config overrides, e.g. adapt.iterations=60 terrain.mud_friction=0.5"
    )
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
    from salamander_mjx import config as C

    adapt = C.to_dict(grad_cfg)["adapt"]
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = {}
    for s in seeds:
        print(f"seed {s}: adapting ({grad_cfg.adapt})")
        res = adaptation.adapt(grad_cfg, seed=s)
        pols = [policy.by_terrain(cpg.PAPER_GROUND, res["mud_params"], "gradient-adapted switch")]
        row = report.row("gradient", evaluation.evaluate(cfg, pols, args.episodes))
        runs[s] = {**res, "row": row}
        partial = {"seeds": seeds, "args": vars(args), "adapt": adapt, "runs": runs}
        rundir.save_json(out / "gradient_adapt.json", partial)
        print(
            f"seed {s}: drive in mud {res['mud_params'][cpg.PARAM_NAMES.index('drive')]:.3f}, "
            f"success {row['success']:.3f} +- {row['success_se']:.3f} ({args.episodes} episodes)"
        )
    fixed = report.outcomes(cfg, [], args.episodes, ("paper_ground", "paper_switch", "best_switch"))
    result = {
        "seeds": seeds,
        "args": vars(args),
        "adapt": adapt,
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
