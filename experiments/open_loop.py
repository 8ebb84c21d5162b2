"""Fixed CPG gaits on firm ground and in mud: Table 1 columns and a scan over the drive d.

    python -m experiments.open_loop [--config NAME] [--out DIR] [--duration S] [key=value ...]
    python -m experiments.open_loop --starts N [--seed S] [--config NAME] [--out DIR] [key=value ...]
    python -m experiments.open_loop --random-gaits N [--seed S] [--duration S] [--config NAME] [--out DIR] ...

Everything runs as one batched, jitted MJX call. Without --starts: one rollout per gait and
surface from the deterministic start (task.reset_phase_noise=0, task.reset_limb_jitter=0 unless
overridden), plus a drive scan; writes <out>/summary.csv, drive_scan.csv and PNG plots.
With --starts N: the Table 1 gaits (and slow limbs) on all-ground and all-mud, N random starts
each (the config's reset noise; start i from key i of PRNGKey(seed), the same starts for every
row), reporting medians and 10-90 % ranges of progress, speed and |heading|, and the fractions
upside down and reset; writes <out>/starts_summary.csv, starts.csv and starts_spread.png.
Either way it prints a table and the simulation-core acceptance checks (measured, pass/fail).
With --random-gaits N: N CPG parameter vectors drawn uniformly over the action ranges (what an
exploring learner sends), each walking the config's course from its own random start for --duration
(default: the episode length), counting the runs with a NaN, with an explosion-guard reset, and
upside down at some control step; writes <out>/random_gaits.json (every gait's parameters and
outcome, to replay the bad ones).
The course itself (60 s episodes, every outcome) is measured by `experiments.mud_gait_search
--drives`.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys
import time

import numpy as np

from experiments._setup import cli_config, set_cpu_devices, setup_jax

FAR = 1.0e4  # [m] a mud boundary far beyond any 20 s rollout


def _random_gaits(cfg, sm, args) -> int:
    """--random-gaits: N uniform random CPG parameter vectors on the course; counts NaN, resets and
    turning over (each gait from its own random start), writes random_gaits.json."""
    import jax

    from salamander_mjx import rundir

    n = args.random_gaits
    rng = np.random.default_rng(args.seed)
    params = np.asarray(sm.cpg.from_action(rng.uniform(-1.0, 1.0, (n, sm.cpg.N_PARAMS)).astype(np.float32)))
    keys = jax.random.split(jax.random.PRNGKey(args.seed), n)
    t0 = time.time()
    r = sm.open_loop(cfg, params, args.duration, keys=keys)
    wall = time.time() - t0
    nan = ~np.isfinite(r["xy"]).all(axis=(1, 2))
    reset = r["bad_state"] > 0
    up = r["upside_down"]
    progress = np.where(np.isfinite(r["progress"]), r["progress"], np.nan)
    reached = np.nanmax(r["xy"][:, :, 1], axis=1) - r["xy"][:, 0, 1] >= cfg.task.target_distance
    print(f"{n} random gaits on the course, {args.duration:g} s each (seed {args.seed}), {wall:.0f} s wall")
    print("| runs | with NaN | explosion-guard reset | resets in all | upside down | reached the target | "
          "median progress [m] |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    total = int(r["bad_state"].sum())
    print(f"| {n} | {int(nan.sum())} | {int(reset.sum())} ({reset.mean():.3f}) | {total} | "
          f"{int(up.sum())} ({up.mean():.3f}) | {int(reached.sum())} | {np.nanmedian(progress):.2f} |")
    both = int((reset & up).sum())
    print(f"reset and upside down: {both} of the {int(reset.sum())} reset")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [dict(params=p.tolist(), nan=bool(a), resets=int(b), upside_down=bool(c), progress_m=float(d))
            for p, a, b, c, d in zip(params, nan, r["bad_state"], up, progress)]
    rundir.save_json(out / "random_gaits.json", {
        "config": args.config, "overrides": args.overrides, "seed": args.seed, "duration_s": args.duration,
        "n": n, "nan": int(nan.sum()), "reset": int(reset.sum()), "upside_down": int(up.sum()),
        "reached": int(reached.sum()), "wall_s": wall, "gaits": rows})
    print(f"wrote {out / 'random_gaits.json'}")
    return 0


def _fixed_gaits(sm):
    """(name, physical params [26]) of the fixed gaits compared: both Table 1 columns, and the
    ground column with its limbs at half the Table 1 frequency."""
    slow = sm.cpg.PAPER_GROUND.copy()
    slow[sm.cpg.PARAM_NAMES.index("limb_cv1")] = 0.1
    return (("PAPER_GROUND", sm.cpg.PAPER_GROUND), ("PAPER_MUD", sm.cpg.PAPER_MUD), ("slow_limbs", slow))


def _scenarios(cfg, sm):
    """(name, gait, surface, params) rows; surface: ground (no mud), mud (all mud), course."""
    P = sm.cpg.PAPER_GROUND
    rows = []
    for gait, p in _fixed_gaits(sm):
        for surface in ("ground", "mud", "course"):
            rows.append((gait, surface, p))
    drives = np.round(np.linspace(1.0, 5.0, 17), 3)
    for d in drives:
        p = P.copy()
        p[sm.cpg.PARAM_NAMES.index("drive")] = d
        for surface in ("ground", "mud"):
            rows.append((f"drive={d:g}", surface, p))
    return rows, drives


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="default")
    ap.add_argument("--out", default="results/open_loop")
    ap.add_argument("--duration", type=float, default=None,
                    help="rollout length [s] (default 20; --random-gaits: the episode length)")
    ap.add_argument("--starts", type=int, default=0, help="random starts per gait and surface (0: one fixed)")
    ap.add_argument("--seed", type=int, default=0, help="key of the random starts (and gaits)")
    ap.add_argument("--random-gaits", type=int, default=0, metavar="N",
                    help="N random CPG parameter vectors on the course (0: off)")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. terrain.mud_friction=0.2")
    args = ap.parse_args(argv)
    set_cpu_devices()
    setup_jax()
    import salamander_mjx as sm

    if args.starts < 0:
        print(
            f"error: --starts is {args.starts}; expected 0 (one fixed start) or a positive count",
            file=sys.stderr,
        )
        return 2
    if args.random_gaits < 0 or (args.random_gaits and args.starts):
        print(f"error: --random-gaits is {args.random_gaits}; expected a positive count, without --starts",
              file=sys.stderr)
        return 2
    if args.duration is not None and not 0 < args.duration <= 1e4:
        print(f"error: --duration is {args.duration}; expected seconds in (0, 10000]", file=sys.stderr)
        return 2
    if args.random_gaits > 0:
        cfg = cli_config(args.config, ["sim.ctrl_dt=0.1", *args.overrides])
        if cfg is None:
            return 2
        if args.duration is None:
            args.duration = cfg.task.episode_length_s
        return _random_gaits(cfg, sm, args)
    if args.duration is None:
        args.duration = 20.0
    if args.starts > 0:
        cfg = cli_config(args.config, ["sim.ctrl_dt=0.1", *args.overrides])
        return 2 if cfg is None else _random_starts(cfg, sm, args)
    # The acceptance figures are for the deterministic start and 0.1 s control steps (docs/model.md;
    # the learner's 1 s steps would only coarsen the traces); a later override wins.
    cfg = cli_config(
        args.config,
        ["task.reset_phase_noise=0", "task.reset_limb_jitter=0", "sim.ctrl_dt=0.1", *args.overrides],
    )
    if cfg is None:
        return 2
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, drives = _scenarios(cfg, sm)
    t_cfg = cfg.terrain
    start = np.array([{"ground": FAR, "mud": -FAR, "course": t_cfg.mud_start}[s] for _, s, _ in rows])
    end = np.array([{"ground": 2 * FAR, "mud": FAR, "course": t_cfg.mud_end}[s] for _, s, _ in rows])
    params = np.stack([p for _, _, p in rows])
    t0 = time.time()
    r = sm.open_loop(cfg, params, args.duration, mud_start=start, mud_end=end)
    wall = time.time() - t0
    xy, T = r["xy"], r["time"]
    disp = xy[:, -1] - xy[:, 0]
    heading = np.degrees(np.arctan2(disp[:, 0], disp[:, 1]))
    speed = r["progress"] / T[-1]
    import jax

    print(
        f"{len(rows)} rollouts of {T[-1]:.1f} s in one batched call on {jax.device_count()} device(s): "
        f"{wall:.1f} s wall (incl. compile)"
    )

    # Summary table.
    summary = []
    for i, (gait, surface, _) in enumerate(rows):
        if gait.startswith("drive="):
            continue
        summary.append(
            dict(
                gait=gait,
                surface=surface,
                progress_m=r["progress"][i],
                speed_m_s=speed[i],
                heading_deg=heading[i],
                resets=int(r["bad_state"][i]),
            )
        )
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]))
        w.writeheader()
        w.writerows(summary)
    print(
        f"\n{'gait':<14}{'surface':<8}{'progress [m]':>13}{'speed [m/s]':>12}"
        f"{'heading [deg]':>14}{'resets':>7}"
    )
    for s in summary:
        print(
            f"{s['gait']:<14}{s['surface']:<8}{s['progress_m']:>13.3f}{s['speed_m_s']:>12.4f}"
            f"{s['heading_deg']:>14.1f}{s['resets']:>7d}"
        )

    # Drive scan.
    scan = {}
    for i, (gait, surface, _) in enumerate(rows):
        if gait.startswith("drive="):
            scan.setdefault(float(gait[6:]), {})[surface] = speed[i]
    with open(out / "drive_scan.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["drive", "speed_ground_m_s", "speed_mud_m_s"])
        for d in drives:
            w.writerow([d, scan[float(d)]["ground"], scan[float(d)]["mud"]])
    print("\ndrive scan (other parameters PAPER_GROUND): d, ground speed, mud speed [m/s]")
    for d in drives:
        print(f"  {d:5.2f} {scan[float(d)]['ground']:8.4f} {scan[float(d)]['mud']:8.4f}")

    # Acceptance checks of the simulation core (measured, reported either way).
    def find(g, s):
        return next(i for i, (gg, ss, _) in enumerate(rows) if gg == g and ss == s)

    ig, im = find("PAPER_GROUND", "ground"), find("PAPER_GROUND", "mud")
    v_ground, v_mud = speed[ig], speed[im]
    candidates = {
        f"{g} ({s})": speed[i] for i, (g, s, _) in enumerate(rows) if s == "mud" and g != "PAPER_GROUND"
    }
    best = max(candidates, key=candidates.get)
    print(
        f"\nbest other gait in mud: {best}, {candidates[best]:.4f} m/s = "
        f"{candidates[best] / max(v_mud, 1e-9):.1f}x PAPER_GROUND (information; the course is judged by "
        "experiments.mud_gait_search --drives)"
    )
    checks = [
        (
            f"ground: PAPER_GROUND progress {r['progress'][ig]:.2f} m in {T[-1]:.0f} s (>= 1.0 m), "
            f"heading {heading[ig]:.1f} deg (|.| <= 30)",
            r["progress"][ig] >= 1.0 and abs(heading[ig]) <= 30,
        ),
        (
            f"mud: PAPER_GROUND speed {v_mud:.4f} m/s = {100 * v_mud / v_ground:.0f} % of ground (<= 25 %)",
            v_mud <= 0.25 * v_ground,
        ),
        (f"no resets (bad states): {int(r['bad_state'].sum())}", int(r["bad_state"].sum()) == 0),
    ]
    print("\nacceptance (simulation core):")
    for text, ok in checks:
        print(f"  [{'PASS' if ok else 'FAIL'}] {text}")
    _plots(out, sm, cfg, rows, r, drives, scan)
    print(
        f"\nwrote {out}/summary.csv, drive_scan.csv, trajectories.png, course.png, drive_scan.png, "
        "cpg_traces.png"
    )
    return 0


def _random_starts(cfg, sm, args) -> int:
    """--starts N: Table 1 gaits on all-ground and all-mud from N random starts each."""
    import jax

    n = args.starts
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [(g, s, p) for g, p in _fixed_gaits(sm) for s in ("ground", "mud")]
    k = len(rows)
    start = np.repeat([FAR if s == "ground" else -FAR for _, s, _ in rows], n)
    end = np.repeat([2 * FAR if s == "ground" else FAR for _, s, _ in rows], n)
    params = np.repeat(np.stack([p for _, _, p in rows]), n, axis=0)
    keys = np.tile(np.asarray(jax.random.split(jax.random.PRNGKey(args.seed), n)), (k, 1))
    t0 = time.time()
    r = sm.open_loop(cfg, params, args.duration, keys=keys, mud_start=start, mud_end=end)
    wall = time.time() - t0
    T = r["time"][-1]
    disp = r["xy"][:, -1] - r["xy"][:, 0]
    heading = np.abs(np.degrees(np.arctan2(disp[:, 0], disp[:, 1]))).reshape(k, n)
    progress = r["progress"].reshape(k, n)
    speed = progress / T
    up = r["upside_down"].reshape(k, n)
    bad = r["bad_state"].reshape(k, n)
    print(
        f"{k} gait/surface rows x {n} random starts of {T:.1f} s in one batched call on "
        f"{jax.device_count()} device(s): {wall:.1f} s wall (incl. compile)"
    )
    summary = []
    for i, (gait, surface, _) in enumerate(rows):
        q = np.percentile(progress[i], [10, 50, 90])
        summary.append(
            dict(
                gait=gait,
                surface=surface,
                starts=n,
                progress_median_m=q[1],
                progress_p10_m=q[0],
                progress_p90_m=q[2],
                speed_median_m_s=np.median(speed[i]),
                abs_heading_median_deg=np.median(heading[i]),
                upside_down_rate=up[i].mean(),
                reset_episodes=int((bad[i] > 0).sum()),
            )
        )
    with open(out / "starts_summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]))
        w.writeheader()
        w.writerows(summary)
    with open(out / "starts.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["gait", "surface", "start", "progress_m", "abs_heading_deg", "upside_down", "resets"])
        for i, (gait, surface, _) in enumerate(rows):
            for j in range(n):
                w.writerow([gait, surface, j, progress[i, j], heading[i, j], int(up[i, j]), int(bad[i, j])])
    print(
        f"\n{'gait':<14}{'surface':<8}{'progress [m] median (10-90 %)':>31}{'speed [m/s]':>12}"
        f"{'|heading| [deg]':>16}{'upside down':>12}{'reset':>6}"
    )
    for s in summary:
        rng = f"{s['progress_median_m']:.3f} ({s['progress_p10_m']:.2f}-{s['progress_p90_m']:.2f})"
        print(
            f"{s['gait']:<14}{s['surface']:<8}{rng:>31}{s['speed_median_m_s']:>12.4f}"
            f"{s['abs_heading_median_deg']:>16.1f}{s['upside_down_rate']:>12.3f}{s['reset_episodes']:>6d}"
        )
    g, m = summary[0], summary[1]  # PAPER_GROUND on ground, in mud
    ratio = m["speed_median_m_s"] / max(g["speed_median_m_s"], 1e-9)
    up_pg = up[:2].mean()
    se = np.sqrt(up_pg * (1 - up_pg) / (2 * n))
    checks = [
        (
            f"ground: PAPER_GROUND median progress {g['progress_median_m']:.2f} m in {T:.0f} s (>= 1.0 m), "
            f"median |heading| {g['abs_heading_median_deg']:.1f} deg (<= 30)",
            g["progress_median_m"] >= 1.0 and g["abs_heading_median_deg"] <= 30,
        ),
        (f"mud: PAPER_GROUND median speed {100 * ratio:.0f} % of its ground speed (<= 25 %)", ratio <= 0.25),
        (
            f"PAPER_GROUND upside down in {up_pg:.3f} +- {se:.3f} of its {2 * n} rollouts (<= 0.02; "
            "the course figure is mud_gait_search's)",
            up_pg <= 0.02,
        ),
        (f"episodes reset by the guard (bad state): {int((bad > 0).sum())} of {k * n}", int(bad.sum()) == 0),
    ]
    print("\nacceptance (simulation core):")
    for text, ok in checks:
        print(f"  [{'PASS' if ok else 'FAIL'}] {text}")
    from salamander_mjx import plots

    plots.save(
        {
            "starts_spread.png": plots.open_loop_spread(
                [f"{gait}\n{surface}" for gait, surface, _ in rows], progress, heading, n, T
            )
        },
        out,
    )
    print(f"\nwrote {out}/starts_summary.csv, starts.csv, starts_spread.png")
    return 0


def _plots(out, sm, cfg, rows, r, drives, scan):
    from salamander_mjx import plots

    fixed = [i for i, (g, _, _) in enumerate(rows) if not g.startswith("drive=")]
    course = [i for i, (_, s, _) in enumerate(rows) if s == "course"]
    sub = lambda idx: {**r, "xy": r["xy"][idx], "terrain": r["terrain"][idx]}  # noqa: E731
    t, sp = sm.cpg.simulate(sm.cpg.PAPER_GROUND, 6.0, cfg.sim.sim_dt, cfg.cpg)
    plots.save(
        {
            "trajectories.png": plots.open_loop_paths(
                [rows[i][0] for i in fixed], [rows[i][1] for i in fixed], sub(fixed), cfg
            ),
            "course.png": plots.open_loop_course([rows[i][0] for i in course], sub(course), cfg),
            "drive_scan.png": plots.drive_scan(
                drives,
                [scan[float(d)]["ground"] for d in drives],
                [scan[float(d)]["mud"] for d in drives],
                cfg,
            ),
            "cpg_traces.png": plots.cpg_traces(t, sp, "open-loop CPG, PAPER_GROUND"),
        },
        out,
    )


if __name__ == "__main__":
    sys.exit(main())
