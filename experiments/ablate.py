"""The defaults against the paper's learning settings, one difference at a time, over seeds.

    python -m experiments.ablate [--out DIR] [--seeds 0,1,2] [--rows default,gamma,...]
                                 [--doc PATH] [--report-only] [key=value ...]

Trains the default config once per seed and row into DIR/<row>/seed-<s>/ (default DIR
runs/ablation): the row `default`, and one row per difference in `salamander_mjx.ablation.FIELDS`
(reward, gamma, tau, batch, critics, noise, anchor, warmup, control_step), each with the paper's
value of that difference (configs/paper.yaml) and everything else the default. After every run it
writes DIR/ablation.json (every run's figures and the commit it finished at) and the table, PATH
(default docs/ablation.md), with the rows done so far.

Runs go row by row (all seeds of a row, then the next row), so a stopped ablation leaves complete
rows. Re-running the same command reuses finished runs, resumes a stopped one from its checkpoint
and refuses a finished run whose config differs from the one asked for. SIGTERM / Ctrl-C stops the
running run at its next chunk (checkpoint saved) and writes the table of what is done.
key=value overrides apply to every row before its difference (e.g. a smaller budget for a look:
`train.total_env_steps=2048`; those runs are not comparable with the default's table: use another
--out and --doc). --report-only rewrites the table from the runs in DIR without training.
Each run is a whole default run (~15-20 min on 2 cores): the full table is ~30 runs, ~8-10 h.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import time


def _git(*args: str) -> str:
    here = pathlib.Path(__file__).resolve().parent
    return subprocess.run(["git", *args], capture_output=True, text=True, cwd=here, check=True).stdout.strip()


def _commit() -> str:
    """HEAD's short hash, "+changes" when tracked files differ from it, "unknown" outside git."""
    try:
        dirty = _git("status", "--porcelain", "--untracked-files=no")
        return _git("rev-parse", "--short", "HEAD") + ("+changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _parse_list(flag: str, text: str, allowed=None, conv=str) -> list:
    try:
        items = [conv(x.strip()) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{flag}: {text!r}: expected a comma-separated list") from None
    if not items or len(set(items)) != len(items):
        raise ValueError(f"{flag}: {text!r}: expected distinct items, at least one")
    if allowed is not None:
        bad = [x for x in items if x not in allowed]
        if bad:
            raise ValueError(f"{flag}: {bad[0]!r} is not a row; allowed: {', '.join(allowed)}")
    return items


def report(out: pathlib.Path, doc: pathlib.Path, rows: list[str], seeds: list[int], command: str,
           overrides=()) -> dict:
    """Read every finished run under `out`, write out/ablation.json and the table `doc` (whose header
    describes the default config with `overrides`, the command's)."""
    from salamander_mjx import ablation
    from salamander_mjx.rundir import RunDir, load_json, save_json

    book = out / "ablation.json"
    commits = (load_json(book) or {}).get("commits", {}) if book.is_file() else {}
    table, pending = [], []
    for name in rows:
        runs, missing = {}, []
        for s in seeds:
            run = RunDir(out / name / f"seed-{s}")
            ev = run.eval() if run.is_run() else None
            if ev is None:
                missing.append(str(s))
                continue
            runs[s] = ablation.run_figures(ev, run.metrics())
        table.append(ablation.row(name, runs))
        if missing:
            pending.append(f"{name} (seed{'s' if len(missing) > 1 else ''} {', '.join(missing)})")
    data = {"rows": table, "commits": commits, "seeds": seeds}
    save_json(book, data)
    head = _commit()
    doc.parent.mkdir(parents=True, exist_ok=True)
    base = ablation.config_for(ablation.DEFAULT, overrides)
    doc.write_text(ablation.markdown(table, len(seeds), head, command, pending, base))
    from salamander_mjx import plots

    plots.save({doc.with_suffix(".png").name: plots.ablation_rows(table)}, doc.parent)
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/ablation", help="the runs, DIR/<row>/seed-<s>")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (>= 3 for a table to read)")
    ap.add_argument("--rows", default=None, help="comma-separated rows (default: all, in order)")
    ap.add_argument("--doc", default="docs/ablation.md", help="the table (markdown)")
    ap.add_argument("--report-only", action="store_true", help="rewrite the table, train nothing")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("overrides", nargs="*", help="config overrides applied to every row first")
    args = ap.parse_args(argv)
    from salamander_mjx import ablation

    try:
        rows = _parse_list("--rows", args.rows, ablation.names()) if args.rows else list(ablation.names())
        seeds = _parse_list("--seeds", args.seeds, conv=int)
        configs = {(r, s): ablation.config_for(r, args.overrides, s) for r in rows for s in seeds}
    except ValueError as e:  # ConfigError included
        print(f"error: {e}", file=sys.stderr)
        return 2
    out, doc = pathlib.Path(args.out), pathlib.Path(args.doc)
    command = "python -m experiments.ablate" + (f" {' '.join(argv if argv is not None else sys.argv[1:])}")
    command = command.rstrip()
    if args.report_only:
        report(out, doc, rows, seeds, command, args.overrides)
        print(f"wrote {doc} and {out}/ablation.json")
        return 0

    from experiments._setup import set_cpu_devices, setup_jax

    set_cpu_devices()
    setup_jax()
    from salamander_mjx.learners.ddpg import trainer
    from salamander_mjx.rundir import RunDir, load_json, save_json

    book = out / "ablation.json"
    code = _commit()  # the code this process runs (HEAD when it started)
    for (name, s), cfg in configs.items():
        path = out / name / f"seed-{s}"
        try:
            trainer.check_run(cfg, path)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        fresh = RunDir(path).eval() is None
        t0 = time.time()
        result = trainer.train_seed(cfg, path, progress=not args.no_progress)
        if result is None:  # stopped by a signal: its checkpoint is saved
            report(out, doc, rows, seeds, command, args.overrides)
            print(f"stopped during {name} seed {s}; re-run the same command to resume; wrote {doc}")
            return 0
        if fresh:
            data = (load_json(book) or {}) if book.is_file() else {}
            data.setdefault("commits", {})[f"{name}/seed-{s}"] = code
            save_json(book, data)
        report(out, doc, rows, seeds, command, args.overrides)
        print(
            f"{name} seed {s}: success {result['success_rate']:.2f} (s.e. {result['success_se']:.2f}) "
            f"in {(time.time() - t0) / 60:.1f} min; wrote {doc}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
