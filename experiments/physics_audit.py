"""Fixed-gait audit of the physics settings: the same gaits on the same starts under each setting.

    python -m experiments.physics_audit [--variants mjx:implicitfast:2,c:euler:2,...]
                                        [--episodes N] [--out FILE] [overrides ...]
    python -m experiments.physics_audit --perturbation SECONDS [--variants ...] [overrides ...]

Each variant is BACKEND:INTEGRATOR:ITERATIONS[:SIM_DT] (`sim.backend`, `sim.integrator`,
`sim.iterations`, and `sim.sim_dt` in seconds if given).
For each, the best fixed switch and PAPER_GROUND run the whole course from the same `--episodes`
starts (the config's seed; no learning), and the success rate with its binomial standard error and
the outcome fractions are printed as a markdown table and written to FILE (default
results/physics_audit.json). A setting that changes the course outcome of fixed gaits changes
what any learner can reach: run this before reading a learning result as a ceiling.

--perturbation SECONDS instead measures, per variant, how fast a 1e-6 rad change of one body
joint's start angle grows while PAPER_GROUND walks on firm ground for SECONDS
(`analysis.perturbation_growth`: 12 perturbed copies beside the reference, control steps of 0.1 s,
the mud moved out of reach, the start line's deterministic pose: `FIRM_GROUND`) and prints the
spread of their progress and the divergence over time
(default FILE results/perturbation.json). Progress that moves by more than rounding under a
change far below any physical tolerance is a property of the integration, not of the gait.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

DEFAULT_VARIANTS = "mjx:implicitfast:2,c:implicitfast:2,c:implicitfast:50,c:euler:2,mjx:euler:2"
POLICIES = ("best_switch", "paper_ground")
FIRM_GROUND = ["terrain.mud_start=900", "terrain.mud_end=1000", "task.reset_phase_noise=0",
               "task.reset_limb_jitter=0"]
"""--perturbation's course: firm ground only (the blend has compact support), the start line's one
deterministic pose (oscillators at `cpg.initial_state`)."""


def parse_variants(text: str) -> list[tuple]:
    """'mjx:euler:2,c:implicitfast:50:0.001' -> [("mjx", "euler", 2, None), ("c", "implicitfast", 50,
    0.001)]; ValueError naming the bad one."""
    out = []
    for item in text.split(","):
        parts = item.strip().split(":")
        dt = None
        if len(parts) == 4:
            try:
                dt = float(parts[3])
            except ValueError:
                dt = None
            if dt is None or not dt > 0:
                raise ValueError(
                    f"--variants item {item!r}: SIM_DT {parts[3]!r} is not a positive time in seconds"
                )
        if len(parts) not in (3, 4) or not parts[2].isdigit():
            raise ValueError(
                f"--variants item {item!r} is not BACKEND:INTEGRATOR:ITERATIONS[:SIM_DT] "
                "(e.g. mjx:implicitfast:2 or c:euler:2:0.01)"
            )
        out.append((parts[0], parts[1], int(parts[2]), dt))
    return out


def _label(variant) -> str:
    backend, integrator, iterations, dt = variant
    return f"{backend} | {integrator} | {iterations} | {'config' if dt is None else f'{dt * 1e3:g} ms'}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default=DEFAULT_VARIANTS,
                    help="BACKEND:INTEGRATOR:ITERATIONS, comma-separated")
    ap.add_argument("--episodes", type=int, default=128, help="starts per variant (paired across variants)")
    ap.add_argument("--config", default="default")
    ap.add_argument("--out", default=None, help="results/physics_audit.json (results/perturbation.json)")
    ap.add_argument("--perturbation", type=float, default=None, metavar="SECONDS",
                    help="measure the growth of a 1e-6 rad start perturbation over SECONDS instead")
    ap.add_argument("overrides", nargs="*", help="config overrides applied to every variant")
    args = ap.parse_args(argv)
    if args.perturbation is not None and not 0 < args.perturbation <= 600:
        print(f"error: --perturbation is {args.perturbation}; expected seconds in (0, 600]", file=sys.stderr)
        return 2
    if args.out is None:
        mode = "perturbation" if args.perturbation is not None else "physics_audit"
        args.out = f"results/{mode}.json"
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
    # firm ground only: the mud moved out of reach (the blend has compact support)
    firm = [*FIRM_GROUND, "sim.ctrl_dt=0.1"] if args.perturbation else []
    for backend, integrator, iterations, dt in variants:  # every config is validated before anything runs
        over = [*firm, *args.overrides, f"sim.backend={backend}", f"sim.integrator={integrator}",
                f"sim.iterations={iterations}"] + ([] if dt is None else [f"sim.sim_dt={dt}"])
        cfg = cli_config(args.config, over)
        if cfg is None:
            return 2
        cfgs.append(cfg)
    if args.perturbation is not None:
        return _perturbation(args, variants, cfgs)

    import numpy as np

    import salamander_mjx as sm
    from salamander_mjx import evaluation, policy, rundir

    rows = []
    print("| backend | integrator | iterations | policy | success (s.e.) | left sideways | bad state | "
          "time limit | wall [s] |")
    print("| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    for (backend, integrator, iterations, _), cfg in zip(variants, cfgs):
        t0 = time.time()
        gaits = [policy.load(p) for p in POLICIES]
        results = evaluation.evaluate(cfg, gaits, args.episodes, env=sm.make_env(cfg))
        wall = time.time() - t0
        for name, r in zip(POLICIES, results):
            p = float(r["success_rate"])
            row = dict(backend=backend, integrator=integrator, iterations=iterations, sim_dt_s=cfg.sim.sim_dt,
                       policy=name, episodes=args.episodes, success_rate=p,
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


def _perturbation(args, variants, cfgs) -> int:
    import numpy as np

    from salamander_mjx import analysis, cpg, rundir

    rows = []
    print("| backend | integrator | iterations | step | progress in "
          f"{args.perturbation:g} s [m] | spread of 13 | divergence at 1 s | at the end | "
          "log10 growth per s | wall [s] |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for variant, cfg in zip(variants, cfgs):
        t0 = time.time()
        r = analysis.perturbation_growth(cfg, cpg.PAPER_GROUND, args.perturbation)
        wall = time.time() - t0
        med = np.median(r["divergence"], axis=0)
        at1 = float(med[min(len(med) - 1, int(np.searchsorted(r["time"], 1.0 - 1e-9)))])  # at t = 1 s
        row = dict(zip(("backend", "integrator", "iterations", "sim_dt"), variant),
                   sim_dt_s=cfg.sim.sim_dt, progress_m=float(r["progress"][0]),
                   progress_all_m=r["progress"].tolist(), progress_spread=r["progress_spread"],
                   divergence_1s=at1, divergence_end=float(med[-1]), growth_log10_per_s=r["growth_per_s"],
                   wall_s=wall)
        rows.append(row)
        print(f"| {_label(variant)} | {row['progress_m']:.4f} | {row['progress_spread']:.1e} | {at1:.1e} | "
              f"{row['divergence_end']:.1e} | {row['growth_log10_per_s']:.2f} | {wall:.0f} |", flush=True)
        rundir.save_json(args.out, {"config": args.config, "overrides": args.overrides,
                                    "seconds": args.perturbation, "eps_rad": 1e-6, "rows": rows})
    print(f"wrote {pathlib.Path(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
