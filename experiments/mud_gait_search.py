"""Is the course solvable by switching gait in mud? A random search over fixed mud gaits.

    python -m experiments.mud_gait_search [--config NAME] [--candidates N] [--top K] [--repeats R]
        [--spread S] [--centre-drive D] [--out DIR] [key=value ...]
    python -m experiments.mud_gait_search --sensitivity DELTA [--repeats R] [--out DIR] [key=value ...]

Every candidate walks the Table 1 ground gait on firm ground and one fixed mud gait in the mud
(`controller.by_terrain`): PAPER_GROUND plus uniform noise of +-S in normalized action units on
every parameter (--centre-drive D: around PAPER_GROUND with its drive set to D, e.g. the best
drive-only mud gait of --drives, so the search asks what the other 25 parameters add). Stage 1
runs each candidate once from the start line (random CPG phases from the config); stage 2 re-runs
the K best R times each with fresh phases and reports their success rates next to PAPER_GROUND
alone, the search centre and the Table 1 switch (PAPER_GROUND -> PAPER_MUD). An upper
reference for what a policy that only switches gait on the terrain flag can reach; all runs are
whole episodes (`salamander_mjx.evaluation.evaluate`), batched. Writes <out>/mud_gait_search.json and .png.

--sensitivity DELTA instead moves one parameter at a time by -DELTA and +DELTA (normalized units)
from PAPER_GROUND in the mud and runs each of those 52 gaits (and PAPER_GROUND) R times: which
single directions help in this mud. Writes <out>/mud_sensitivity.json and .png.

--drives D1,D2,... instead runs PAPER_GROUND alone, the Table 1 switch (PAPER_GROUND -> PAPER_MUD)
and PAPER_GROUND with only the drive changed to each Di in the mud, --repeats R episodes each
from the same R starts (paired, one batch), and
reports every outcome (reached, left sideways, behind, exploded, time limit) and the fraction of
episodes in which the robot turned upside down: how far a drive-only adaptation can go on this
course, and what it loses the rest to. Writes <out>/mud_drives.json and .png.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

from experiments._setup import (
    add_distributed_args,
    cli_config,
    distributed,
    is_writer,
    set_cpu_devices,
    setup_jax,
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.mud_gait_search", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--config", default="default")
    ap.add_argument("--candidates", type=int, default=256)
    ap.add_argument("--top", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=16)
    ap.add_argument("--spread", type=float, default=0.35, help="noise half-width, normalized action units")
    ap.add_argument(
        "--centre-drive",
        type=float,
        default=None,
        metavar="D",
        help="random search around PAPER_GROUND with this drive (default: PAPER_GROUND itself)",
    )
    ap.add_argument(
        "--sensitivity",
        type=float,
        default=None,
        metavar="DELTA",
        help="one-parameter-at-a-time mode: move each parameter by -+DELTA (normalized)",
    )
    ap.add_argument(
        "--drives",
        default=None,
        metavar="D1,D2,...",
        help="mud-drive mode: PAPER_GROUND with only the drive changed in mud, full outcomes",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/mud_gait_search")
    ap.add_argument("overrides", nargs="*")
    add_distributed_args(ap)
    args = ap.parse_args(argv)
    cfg = cli_config(args.config, args.overrides)
    if cfg is None:
        return 2
    set_cpu_devices()
    if not distributed(args):
        return 2
    setup_jax()
    import salamander_mjx as sm
    from salamander_mjx import cpg, parallel, policy

    a_ground = np.asarray(cpg.to_action(cpg.PAPER_GROUND))
    rng = np.random.default_rng(args.seed)
    centre = a_ground
    if args.centre_drive is not None:
        try:
            centre = np.asarray(cpg.to_action(policy.with_drive(cpg.PAPER_GROUND, args.centre_drive)))
        except ValueError as e:
            print(f"--centre-drive={args.centre_drive:g}: {e}", file=sys.stderr)
            return 2
    cand = np.clip(centre + rng.uniform(-args.spread, args.spread, (args.candidates, 26)), -1, 1).astype(
        np.float32
    )

    def run(mud_actions, seed):
        """One episode per row of mud_actions [n, 26] (PAPER_GROUND on ground), starts from `seed`:
        one terrain-switch policy whose mud row differs per env (padded to the device count)."""
        n = mud_actions.shape[0]
        size = parallel.padded_size(n)
        mud = np.concatenate([mud_actions, np.repeat(mud_actions[-1:], size - n, 0)])
        p = policy.Policy(np.stack([np.broadcast_to(a_ground, mud.shape), mud]), "by_terrain", "mud gaits")
        c = cfg if seed == cfg.seed else sm.config.from_dict({**sm.config.to_dict(cfg), "seed": seed})
        ev = sm.evaluate(c, p, size)
        return ev["reached"][:n], ev["progress"][:n], ev["time_to_target"][:n]

    if args.sensitivity is not None:
        return _sensitivity(args, cfg, run, a_ground)
    if args.drives is not None:
        return _drives(args, cfg)
    t0 = time.time()
    reached, progress, _ = run(cand, cfg.seed)
    score = progress + 10.0 * reached  # reached first, then progress
    top = np.argsort(-score)[: args.top]
    # Stage 2: the top K, PAPER_GROUND, the search centre (when it is not PAPER_GROUND), the Table 1 switch.
    refs = (
        [a_ground]
        + ([centre] if args.centre_drive is not None else [])
        + [np.asarray(cpg.to_action(cpg.PAPER_MUD))]
    )
    rows = np.concatenate(
        [np.repeat(cand[top], args.repeats, 0)] + [np.repeat(r[None], args.repeats, 0) for r in refs]
    )
    r2, p2, t2 = run(rows, cfg.seed + 1)
    wall = time.time() - t0
    if not is_writer():  # over several processes: process 0 writes and prints
        return 0
    K, R = args.top, args.repeats
    ref_success = [float(r2[K * R + i * R : K * R + (i + 1) * R].mean()) for i in range(len(refs))]
    res = {
        "stage1_success_rate": float(reached.mean()),
        "stage1_candidates": args.candidates,
        "top": [],
        "paper_ground_success": ref_success[0],
        "centre_success": ref_success[1] if args.centre_drive is not None else ref_success[0],
        "centre_drive": args.centre_drive,
        "paper_switch_success": ref_success[-1],
        "repeats": R,
        "wall_time_s": wall,
    }
    for k in range(K):
        sl = slice(k * R, (k + 1) * R)
        res["top"].append(
            {
                "success_rate": float(r2[sl].mean()),
                "mean_progress_m": float(p2[sl].mean()),
                "median_time_to_target_s": float(np.nanmedian(t2[sl])) if r2[sl].any() else None,
                "mud_params": [float(x) for x in cpg.from_action(cand[top[k]])],
            }
        )
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mud_gait_search.json").write_text(json.dumps(res, indent=1))
    print(f"stage 1: {args.candidates} mud gaits once each: {reached.mean():.2f} reach the target")
    print(
        f"stage 2 ({R} fresh starts each): PAPER_GROUND {res['paper_ground_success']:.2f}, "
        + (f"search centre {res['centre_success']:.2f}, " if args.centre_drive is not None else "")
        + f"Table 1 switch {res['paper_switch_success']:.2f}"
    )
    for k, t in enumerate(res["top"]):
        p = dict(zip(cpg.PARAM_NAMES, t["mud_params"]))
        print(
            f"  top {k + 1}: success {t['success_rate']:.2f}, "
            f"progress {t['mean_progress_m']:.2f} m; mud drive "
            f"{p['drive']:.2f}, phi_within_limb {p['phi_within_limb']:.2f}, body_cR1 {p['body_cR1']:.3f}"
        )
    print(f"wall {wall:.0f} s; wrote {out}/mud_gait_search.json")
    from salamander_mjx import plots

    centre = (
        []
        if args.centre_drive is None
        else [(f"centre (drive {args.centre_drive:g})", res["centre_success"], "grey")]
    )
    bars = (
        [(f"top {k + 1}", t["success_rate"], "tab:blue") for k, t in enumerate(res["top"])]
        + [("PAPER_GROUND", res["paper_ground_success"], "k")]
        + centre
        + [("Table 1 switch", res["paper_switch_success"], "saddlebrown")]
    )
    plots.save(
        {
            "mud_gait_search.png": plots.success_bars(
                [b[0] for b in bars],
                [b[1] for b in bars],
                [b[2] for b in bars],
                R,
                "fixed mud gaits (PAPER_GROUND on ground): reach 4 m in time",
            )
        },
        out,
    )
    return 0


def _sensitivity(args, cfg, run, a_ground) -> int:
    from salamander_mjx import cpg

    if not 0.0 < args.sensitivity <= 2.0:
        print(
            f"--sensitivity={args.sensitivity}: allowed: a step in (0, 2] normalized action units",
            file=sys.stderr,
        )
        return 2
    R, d = args.repeats, args.sensitivity
    gaits = [a_ground]
    for i in range(26):
        for sign in (-1.0, 1.0):
            a = a_ground.copy()
            a[i] = np.clip(a[i] + sign * d, -1.0, 1.0)
            gaits.append(a)
    t0 = time.time()
    reached, progress, _ = run(np.repeat(np.stack(gaits), R, 0).astype(np.float32), cfg.seed)
    wall = time.time() - t0
    if not is_writer():
        return 0
    rate = reached.reshape(-1, R).mean(1)
    prog = progress.reshape(-1, R).mean(1)
    res = {
        "delta": d,
        "repeats": R,
        "wall_time_s": wall,
        "paper_ground": {"success_rate": float(rate[0]), "mean_progress_m": float(prog[0])},
        "params": {
            n: {
                "minus": {"success_rate": float(rate[1 + 2 * i]), "mean_progress_m": float(prog[1 + 2 * i])},
                "plus": {"success_rate": float(rate[2 + 2 * i]), "mean_progress_m": float(prog[2 + 2 * i])},
            }
            for i, n in enumerate(cpg.PARAM_NAMES)
        },
    }
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mud_sensitivity.json").write_text(json.dumps(res, indent=1))
    print(f"PAPER_GROUND in mud: success {rate[0]:.2f}, progress {prog[0]:.2f} m ({R} random starts each)")
    for i, n in enumerate(cpg.PARAM_NAMES):
        print(
            f"  {n:18s} -{d}: {rate[1 + 2 * i]:.2f} ({prog[1 + 2 * i]:.2f} m)   +{d}: {rate[2 + 2 * i]:.2f} "
            f"({prog[2 + 2 * i]:.2f} m)"
        )
    print(f"wall {wall:.0f} s; wrote {out}/mud_sensitivity.json")
    from salamander_mjx import plots

    plots.save({"mud_sensitivity.png": plots.sensitivity_bars(rate[1::2], rate[2::2], rate[0], d, R)}, out)
    return 0


def _drives(args, cfg) -> int:
    import salamander_mjx as sm
    from salamander_mjx import cpg, plots, policy

    try:
        drives = [float(x) for x in args.drives.split(",")]
        gaits = [policy.load("paper_ground"), policy.load("paper_switch")] + [
            policy.by_terrain(cpg.PAPER_GROUND, policy.with_drive(cpg.PAPER_GROUND, d), f"mud drive {d:g}")
            for d in drives
        ]
    except ValueError as e:
        print(
            f"--drives={args.drives!r}: {e}; allowed: comma-separated drives within the drive's range",
            file=sys.stderr,
        )
        return 2
    names = [g.name for g in gaits]
    t0 = time.time()
    results = sm.evaluate(cfg, gaits, args.repeats)
    wall = time.time() - t0
    if not is_writer():
        return 0
    rows = [
        {
            "gait": n,
            "mud_drive": (None if i < 2 else drives[i - 2]),
            "success_rate": r["success_rate"],
            "mean_progress_m": float(np.mean(r["progress"])),
            "outcome": r["outcome"],
            "flipped_rate": r["flipped_rate"],
            "reached_if_flipped": (float(r["reached"][r["flipped"]].mean()) if r["flipped"].any() else None),
        }
        for i, (n, r) in enumerate(zip(names, results))
    ]
    res = {"episodes": args.repeats, "seed": cfg.seed, "wall_time_s": wall, "gaits": rows}
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mud_drives.json").write_text(json.dumps(res, indent=1))
    print(f"{args.repeats} paired starts each (seed {cfg.seed}); PAPER_GROUND on ground:")
    for r in rows:
        o = r["outcome"]
        print(
            f"  {r['gait']:16s} reached {o['reached']:.2f}  left {o['left_side']:.2f}  "
            f"behind {o['behind']:.2f}  "
            f"exploded {o['bad_state']:.2f}  time {o['time_limit']:.2f}  upside down {r['flipped_rate']:.2f}"
        )
    print(f"wall {wall:.0f} s; wrote {out}/mud_drives.json")
    plots.save(
        {
            "mud_drives.png": plots.outcome_bars(
                [r["gait"] for r in rows],
                [r["outcome"] for r in rows],
                [r["flipped_rate"] for r in rows],
                args.repeats,
                "PAPER_GROUND on ground; in mud Table 1 mud column or only the drive changed",
            )
        },
        out,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
