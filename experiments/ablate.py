"""The defaults against the paper's learning settings, one difference at a time, over seeds.

    python -m experiments.ablate [--out DIR] [--seeds 0,1,2] [--rows default,gamma,...]
                                 [--doc PATH] [--book BOOK] [--report-only] [key=value ...]

Trains the default config once per seed and row into DIR/<row>/seed-<s>/ (default DIR
runs/ablation): the row `default`, and one row per difference in `salamander_mjx.ablation.FIELDS`
(reward, gamma, tau, batch, critics, noise, anchor, warmup, control_step), each with the paper's
value of that difference (configs/paper.yaml) and everything else the default. After every run it
writes the table, PATH (default docs/ablation.md), with the rows done so far, and its book, BOOK
(default: PATH with .json, beside it): every run's figures, config and the commit it finished at.

The book is kept with the table (commit it with docs/ablation.md): a run recorded there whose
directory is not under DIR (another checkout, a deleted runs/) is still in the table and is not
trained again; a run directory under DIR supersedes its record. To train a recorded run again,
delete its entry from the book.

Runs go row by row (all seeds of a row, then the next row), so a stopped ablation leaves complete
rows. Re-running the same command reuses finished runs, resumes a stopped one from its checkpoint
and refuses a finished run whose config differs from the one asked for. SIGTERM / Ctrl-C stops the
running run at its next chunk (checkpoint saved) and writes the table of what is done.
key=value overrides apply to every row before its difference (e.g. a smaller budget for a look:
`train.total_env_steps=2048`; those runs are not comparable with the default's table: use another
--out and --doc). --report-only rewrites the table from the runs in DIR and the book without
training.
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


def _book_path(doc: pathlib.Path, book: str | None) -> pathlib.Path:
    return pathlib.Path(book) if book else doc.with_suffix(".json")


def _load_book(path: pathlib.Path) -> dict:
    from salamander_mjx.rundir import load_json

    data = (load_json(path) or {}) if path.is_file() else {}
    data.setdefault("runs", {})
    return data


def _record_diff(record: dict, cfg) -> str:
    """'' when a recorded run was trained with `cfg` (fields added since take their defaults), else
    the first field that differs."""
    from salamander_mjx import config as C
    from salamander_mjx.training import config_diff

    have = C.core_dict(C.from_dict(record["config"]))
    return config_diff(have, C.core_dict(cfg)).replace("in the checkpoint", "in the record").replace(
        "in config.yaml", "asked for"
    )


def report(out: pathlib.Path, doc: pathlib.Path, rows: list[str], seeds: list[int], command: str,
           overrides=(), book: str | None = None, trained: dict | None = None) -> dict:
    """Read every finished run under `out` and the runs recorded in the book (default: `doc` with
    .json, beside it), write the book and the table `doc` (whose header describes the default config
    with `overrides`, the command's). A run found under `out` is (re-)recorded from its files, with
    its commit from `trained` ({"row/seed-s": commit} of the runs this process finished), else the
    book's, else "unknown"; a run recorded but not found is read from its record when its config is
    the one asked for."""
    from salamander_mjx import ablation
    from salamander_mjx import config as C
    from salamander_mjx.rundir import RunDir, load_json, save_json

    head = _commit()  # before the book and the table are written (they are tracked files)
    path = _book_path(doc, book)
    data = _load_book(path)
    # the commits of runs under `out` another book knows: out/ablation.json (where the book was
    # kept before it moved beside the table, or the book of a table written beside the runs)
    other = (load_json(out / "ablation.json") or {}) if (out / "ablation.json").is_file() else {}
    old_commits = dict(other.get("commits", {}))
    old_commits.update({k: v.get("commit") for k, v in other.get("runs", {}).items() if v.get("commit")})
    old_commits.update(data.get("commits", {}))  # the book's own, before records held them (kept)
    table, pending, mismatched = [], [], []
    for name in rows:
        runs, missing = {}, []
        for s in seeds:
            key = f"{name}/seed-{s}"
            cfg = ablation.config_for(name, overrides, s)
            run = RunDir(out / name / f"seed-{s}")
            ev = run.eval() if run.is_run() else None
            rec = data["runs"].get(key)
            if ev is not None:
                runs[s] = ablation.run_figures(ev, run.metrics())
                # a record made from a run directory knows its commit (not one transcribed from a table)
                from_run = rec is not None and rec.get("source", "").startswith("run directory")
                known = rec.get("commit") if from_run and rec.get("commit") != "unknown" else None
                commit = (trained or {}).get(key) or known or old_commits.get(key)
                data["runs"][key] = {
                    "figures": runs[s], "config": C.core_dict(C.from_dict(run.config())),
                    "commit": commit or "unknown", "source": f"run directory {run.path}",
                }
            elif rec is not None and not _record_diff(rec, cfg):
                runs[s] = rec["figures"]
            else:
                missing.append(str(s))
                if rec is not None:
                    mismatched.append(key)
        table.append(ablation.row(name, runs, data.get("recorded_rows", {}).get(name)))
        if missing:
            pending.append(f"{name} (seed{'s' if len(missing) > 1 else ''} {', '.join(missing)})")
    notes = list(data.get("notes", []))
    if mismatched:
        notes.append(f"Recorded in `{path.name}` with another config than this command's, so not in "
                     f"the table: {', '.join(mismatched)}.")
    data.update(rows=table, seeds=seeds)
    data.setdefault(
        "about",
        f"The figures, config and commit of every run of the ablation table {doc.name} "
        "(experiments/ablate.py): kept beside the table, so the table can be continued and rewritten "
        "where the run directories are not.",
    )
    save_json(path, data)
    doc.parent.mkdir(parents=True, exist_ok=True)
    base = ablation.config_for(ablation.DEFAULT, overrides)
    doc.write_text(ablation.markdown(table, len(seeds), head, command, pending, base, notes, path.name))
    from salamander_mjx import plots

    plots.save({doc.with_suffix(".png").name: plots.ablation_rows(table)}, doc.parent)
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/ablation", help="the runs, DIR/<row>/seed-<s>")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (>= 3 for a table to read)")
    ap.add_argument("--rows", default=None, help="comma-separated rows (default: all, in order)")
    ap.add_argument("--doc", default="docs/ablation.md", help="the table (markdown)")
    ap.add_argument("--book", default=None,
                    help="every run's figures, config and commit (default: --doc with .json, beside it)")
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
        report(out, doc, rows, seeds, command, args.overrides, args.book)
        print(f"wrote {doc} and {_book_path(doc, args.book)}")
        return 0

    from experiments._setup import set_cpu_devices, setup_jax

    set_cpu_devices()
    setup_jax()
    from salamander_mjx.learners.ddpg import trainer
    from salamander_mjx.rundir import RunDir

    path_book = _book_path(doc, args.book)
    code = _commit()  # the code this process runs (HEAD when it started)
    for (name, s), cfg in configs.items():
        path = out / name / f"seed-{s}"
        try:
            trainer.check_run(cfg, path)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        rec = _load_book(path_book)["runs"].get(f"{name}/seed-{s}")
        if not RunDir(path).is_run() and rec is not None:
            diff = _record_diff(rec, cfg)
            if diff:
                print(f"error: {name} seed {s} is recorded in {path_book} with another config ({diff}); "
                      "pass another --doc / --book or the same overrides", file=sys.stderr)
                return 2
            print(f"{name} seed {s}: recorded in {path_book} (commit {rec.get('commit')}), reused")
            continue
        fresh = RunDir(path).eval() is None
        t0 = time.time()
        result = trainer.train_seed(cfg, path, progress=not args.no_progress)
        if result is None:  # stopped by a signal: its checkpoint is saved
            report(out, doc, rows, seeds, command, args.overrides, args.book)
            print(f"stopped during {name} seed {s}; re-run the same command to resume; wrote {doc}")
            return 0
        trained = {f"{name}/seed-{s}": code} if fresh else None
        report(out, doc, rows, seeds, command, args.overrides, args.book, trained)
        print(
            f"{name} seed {s}: success {result['success_rate']:.2f} (s.e. {result['success_se']:.2f}) "
            f"in {(time.time() - t0) / 60:.1f} min; wrote {doc}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
