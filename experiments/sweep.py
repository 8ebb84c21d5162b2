"""Terrain sweep from the command line: one batched MJX call over a grid of mud parameters.

    python -m experiments.sweep [--config NAME] [--controller PATH|paper_ground|paper_mud|paper_switch]
        [--duration S] [--out DIR] [--chunk-size N] grid.mud_friction=0.05:1.5:64 [grid.NAME=...]
        [section.field=value ...] [--coordinator HOST:PORT --num-processes N --process-id I]

`grid.NAME=start:stop:num` (inclusive linspace) or `grid.NAME=v1,v2,...` names a terrain parameter
(a field of TerrainConfig); other `key=value` arguments override the config as in experiments.train.
Writes <out>/sweep.csv, <out>/sweep.json (settings, wall time) and PNG plots: speed and progress
against each grid parameter, a heat map of the mud speed for two grid parameters, and (policy) the
CPG parameters the policy used in mud. Over several processes (docs/scale-out.md) the grid is
sharded over every process's devices; process 0 writes and prints, the rows are a one-process
run's.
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
    peer_failed,
    peer_failure,
    set_cpu_devices,
    setup_jax,
)


def _args(argv):
    p = argparse.ArgumentParser(prog="python -m experiments.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="default", help="preset in configs/ or a YAML path")
    p.add_argument(
        "--controller",
        default="paper_ground",
        help="paper_ground, paper_mud, paper_switch (Table 1 ground column on ground, mud column in mud), "
        "a training run directory or a checkpoint .npz",
    )
    p.add_argument("--duration", type=float, default=20.0, help="rollout length [s]")
    p.add_argument("--out", default=None, help="output directory (default results/sweep-<time>)")
    p.add_argument("--chunk-size", type=int, default=256, help="most envs per compiled call")
    p.add_argument(
        "items", nargs="*", help="grid.NAME=start:stop:num | grid.NAME=v1,v2 | section.field=value"
    )
    add_distributed_args(p)
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = _args(argv)
    grid_text = {}
    overrides = []
    for item in args.items:
        if item.startswith("grid."):
            if "=" not in item:
                print(
                    f"error: {item!r}: expected grid.NAME=start:stop:num or grid.NAME=v1,v2,...",
                    file=sys.stderr,
                )
                return 2
            k, v = item[len("grid.") :].split("=", 1)
            grid_text[k] = v
        else:
            overrides.append(item)
    if not grid_text:
        grid_text = {"mud_friction": "0.05:1.5:16"}
    cfg = cli_config(args.config, overrides)
    if cfg is None:
        return 2
    set_cpu_devices()
    if not distributed(args):
        return 2
    import salamander_mjx as sm
    from salamander_mjx import sweeps as S

    try:
        grid = {k: S.parse_range(v) for k, v in grid_text.items()}
        S.grid_points(cfg, S.check_grid(cfg, grid))
        ctrl = sm.policy.load(args.controller)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    setup_jax()
    out = pathlib.Path(args.out or f"results/sweep-{time.strftime('%Y%m%d-%H%M%S')}")
    n = int(np.prod([len(v) for v in grid.values()]))
    if is_writer():
        out.mkdir(parents=True, exist_ok=True)
        print(f"sweep: {n} grid points x {args.duration:g} s, controller {ctrl.name}", flush=True)
    t0 = time.time()
    import jax

    try:
        df = sm.sweep(cfg, ctrl, args.duration, chunk_size=args.chunk_size, **grid)
    except (jax.errors.JaxRuntimeError, ValueError) as e:
        if peer_failure(e):  # over several processes: another one died
            peer_failed(e, "nothing written (a sweep writes its files at the end)")
        raise
    wall = time.time() - t0
    if not is_writer():  # the other processes computed their shards; process 0 writes
        return 0
    df.to_csv(out / "sweep.csv", index=False)
    (out / "sweep.json").write_text(
        json.dumps(
            {
                "controller": ctrl.name,
                "duration_s": df.attrs["duration_s"],
                "grid": {k: list(map(float, v)) for k, v in grid.items()},
                "points": n,
                "wall_time_s": wall,
                "config": args.config,
                "overrides": overrides,
            },
            indent=1,
        )
    )
    from salamander_mjx import plots

    plots.save_sweep_figures(df, out)
    speeds = [c for c in df.columns if c.startswith("mean_speed_")]  # one per terrain kind
    cols = [*grid, "progress", *speeds, "reached", "time_to_target"]
    with __import__("pandas").option_context("display.width", 160, "display.max_rows", 40):
        print(df[cols].to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    print(f"wrote {out}/sweep.csv and plots in {wall:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
