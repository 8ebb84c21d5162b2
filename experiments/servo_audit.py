"""Physics audit of the mud gaits: speed, servo torque and torque-limit saturation against the drive.

    python -m experiments.servo_audit [--course] [--drives 1.8,2.0,...] [--starts N] [--duration S]
                                      [--settle S] [--out DIR] [--config NAME] [key=value ...]

Rows: PAPER_GROUND with the drive changed, and the Table 1 mud column. Without --course each row's
gait runs in mud everywhere from the start line; with --course the robot crosses the course with
PAPER_GROUND on firm ground and the row's gait in mud (the best fixed switch and the Table 1 switch
are rows). N random starts (key i of PRNGKey(7), the same starts for every row), the config's
control interval. It samples the actuators at the end of every control step that starts and ends
in mud after --settle seconds and reports the speed in mud, the fraction of samples at the torque
limit (body and limb servos; with a servo speed limit, `robot.servo_no_load_speed`, the limit left
at the joint's speed), mean |torque|, the head link's height above the mud surface and the
mud's mean structure under the feet in it (1 intact, 0 liquefied: what carries or drops them).
Overrides change the robot or the mud (e.g. `robot.limb_torque=12`). Writes
<out>/servo_audit.csv and prints the table.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import time

import numpy as np

from experiments._setup import cli_config, set_cpu_devices, setup_jax

FAR = 1.0e4  # [m] mud boundaries beyond any rollout: mud everywhere


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="default")
    ap.add_argument("--drives", default="1.8,2.0,2.2,2.4,2.6,3.0", help="comma-separated drives d")
    ap.add_argument("--starts", type=int, default=16, help="random starts per row (>= 1)")
    ap.add_argument("--duration", type=float, default=30.0, help="rollout length [s] (> 11)")
    ap.add_argument("--settle", type=float, default=10.0, help="samples before this time are dropped [s]")
    ap.add_argument(
        "--course",
        action="store_true",
        help="the course (PAPER_GROUND on ground, the row's gait in mud) instead of mud everywhere",
    )
    ap.add_argument("--out", default="results/servo_audit")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. robot.limb_torque=12")
    args = ap.parse_args(argv)
    if args.starts < 1:
        ap.error(f"--starts is {args.starts}; expected a positive count")
    if not 0 <= args.settle < args.duration:
        ap.error(f"--settle is {args.settle}; expected 0 <= settle < --duration ({args.duration})")
    try:
        drives = [float(x) for x in args.drives.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--drives is {args.drives!r}; expected comma-separated numbers, e.g. 2.0,2.5")
    set_cpu_devices()
    setup_jax()
    import jax

    import salamander_mjx as sm
    from salamander_mjx import analysis

    cfg = cli_config(args.config, args.overrides)
    if cfg is None:
        return 2
    P = sm.cpg.PAPER_GROUND
    if args.course:  # the course: PAPER_GROUND on firm ground, the row's gait in mud
        rows = [
            (f"switch to drive {d:g}", sm.policy.by_terrain(P, sm.policy.with_drive(P, d))) for d in drives
        ]
        rows += [("Table 1 switch", sm.policy.load("paper_switch"))]
        terrain_values = {}
    else:  # mud everywhere, from the start line
        rows = [(f"PAPER_GROUND drive {d:g}", sm.policy.fixed(sm.policy.with_drive(P, d))) for d in drives]
        rows += [("PAPER_MUD", sm.policy.fixed(sm.cpg.PAPER_MUD))]
        terrain_values = {"mud_start": -FAR, "mud_end": FAR}
    n = args.starts
    keys = jax.random.split(jax.random.PRNGKey(7), n)
    t0 = time.time()
    r = analysis.servo_load(
        cfg, [c for _, c in rows], args.duration, keys=keys, settle_s=args.settle, **terrain_values
    )
    wall = time.time() - t0
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fields = (
        "mud_speed",
        "mud_time",
        "limb_saturated",
        "body_saturated",
        "limb_torque",
        "body_torque",
        "root_height",
        "foot_structure",
    )
    table = []
    for i, (name, _) in enumerate(rows):
        v = r["mud_speed"][i]
        table.append(
            {
                "gait": name,
                **{f: float(np.nanmean(r[f][i])) for f in fields},
                "speed_se": float(np.nanstd(v, ddof=1) / np.sqrt(np.isfinite(v).sum())) if n > 1 else np.nan,
            }
        )
    with open(out / "servo_audit.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    print(
        f"{'course' if args.course else 'all mud'}, {n} starts a row, {args.duration:g} s "
        f"(mud samples after {args.settle:g} s); limits: body "
        f"{cfg.robot.body_torque:g} N m, limb {cfg.robot.limb_torque:g} N m; {wall:.0f} s wall"
    )
    print(
        f"{'gait':24s} {'speed m/s':>14s} {'limb at limit':>13s} {'body at limit':>13s} "
        f"{'|tau| limb':>10s} {'|tau| body':>10s} {'head z m':>9s} {'mud lambda':>10s}"
    )
    for t in table:
        print(
            f"{t['gait']:24s} {t['mud_speed']:.4f}+-{t['speed_se']:.4f} {t['limb_saturated']:13.2f} "
            f"{t['body_saturated']:13.2f} {t['limb_torque']:10.2f} {t['body_torque']:10.2f} "
            f"{t['root_height']:9.3f} {t['foot_structure']:10.2f}"
        )
    print(f"wrote {out / 'servo_audit.csv'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
