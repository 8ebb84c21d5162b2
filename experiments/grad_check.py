"""jax.grad of progress through the MJX rollout against central finite differences, by horizon.

    python -m experiments.grad_check [--horizons 0.1,0.5,1,2] [--starts 4] [--out DIR]
                                     [--no-strict] [--config NAME] [key=value ...]

PAPER_GROUND in mud from the start line (terrain.mud_start=-10), in the differentiable mode
(sim.iterations=1, sim.cone=pyramidal, 0.1 s control steps; overrides win, and --no-strict lets
other solver settings through to measure them). For each horizon and random start (key i of
PRNGKey(1)) it compares d progress / d {drive, limb_cv1, mud_friction, mud_drag_foot} with the
central difference, and with the central difference at half the step (where those two disagree the
rollout is not smooth at that scale). The mean over starts is compared too: averaging is what
smooths a chaotic rollout. Writes <out>/grad_check.csv and grad_check.png; prints a table.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import time

import numpy as np

from experiments._setup import cli_config, set_cpu_devices, setup_jax


CHECK_COURSE = ["terrain.mud_start=-10"]  # mud from the start: the gradients measured are the mud's


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="default")
    ap.add_argument("--horizons", default="0.1,0.5,1,2", help="comma-separated rollout lengths [s]")
    ap.add_argument("--starts", type=int, default=4, help="random starts per horizon (>= 1)")
    ap.add_argument(
        "--no-strict", action="store_true", help="allow solver settings outside the differentiable mode"
    )
    ap.add_argument("--out", default="results/grad_check")
    ap.add_argument(
        "overrides", nargs="*", help="config overrides, e.g. sim.cone=elliptic (with --no-strict)"
    )
    args = ap.parse_args(argv)
    if args.starts < 1:
        ap.error(f"--starts is {args.starts}; expected a positive count")
    try:
        horizons = [float(x) for x in args.horizons.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--horizons is {args.horizons!r}; expected comma-separated seconds, e.g. 0.1,1")
    if not horizons or min(horizons) <= 0:
        ap.error(f"--horizons is {args.horizons!r}; expected positive seconds")
    set_cpu_devices()
    setup_jax()
    from salamander_mjx.config import DIFFERENTIABLE  # the differentiable mode's overrides
    from salamander_mjx import gradients

    cfg = cli_config(args.config, [*DIFFERENTIABLE, *CHECK_COURSE, *args.overrides])
    if cfg is None:
        return 2
    if not args.no_strict:
        try:
            gradients.require_differentiable(cfg)
        except ValueError as e:
            print(f"error: {e} (or pass --no-strict)")
            return 2
    t0 = time.time()
    rows = gradients.check(cfg, horizons, n_starts=args.starts, strict=not args.no_strict)
    wall = time.time() - t0
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "grad_check.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(
        f"sim.iterations={cfg.sim.iterations} sim.cone={cfg.sim.cone}, {args.starts} starts, "
        f"mud from the start line; {wall:.0f} s"
    )
    print(
        f"{'horizon s':>9s} {'variable':14s} {'starts within 5 %':>17s} {'median rel err':>14s} "
        f"{'mean: grad':>11s} {'fd':>11s} {'fd(h/2)':>11s} {'NaN':>4s}"
    )
    variables = list(dict.fromkeys(r["variable"] for r in rows))
    summary = {}
    for h in horizons:
        for v in variables:
            per = [r for r in rows if r["horizon_s"] == h and r["variable"] == v and r["start"] >= 0]
            mean = next(r for r in rows if r["horizon_s"] == h and r["variable"] == v and r["start"] < 0)
            errs = np.array([r["rel_err"] for r in per])
            nan = int(np.sum(~np.isfinite([r["grad"] for r in per])))
            within = float(np.mean(errs <= 0.05))
            summary[(h, v)] = (within, float(np.nanmedian(errs)), mean["rel_err"])
            print(
                f"{h:9g} {v:14s} {within:17.2f} {np.nanmedian(errs):14.3g} {mean['grad']:+11.3e} "
                f"{mean['fd']:+11.3e} {mean['fd_half']:+11.3e} {nan:4d}"
            )
    _plot(rows, horizons, variables, out / "grad_check.png")
    print(f"wrote {out / 'grad_check.csv'}, {out / 'grad_check.png'}")
    return 0


def _plot(rows, horizons, variables, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for v in variables:
        ys = []
        for h in horizons:  # median over the starts where the function moves at all
            errs = [
                r["rel_err"]
                for r in rows
                if r["horizon_s"] == h and r["variable"] == v and r["start"] >= 0 and r["fd"] != 0
            ]
            ys.append(max(float(np.median(errs)), 1e-7) if errs else np.nan)
        label = f"{v} (median of starts)" if np.isfinite(ys).any() else f"{v}: gradient and FD both 0"
        ax.plot(horizons, ys, "o-", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.axhline(0.05, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("horizon [s]")
    ax.set_ylabel("|grad - FD| / |FD|")
    ax.set_title("jax.grad through MJX vs central differences", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
