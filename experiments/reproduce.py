"""The paper's evidence from one command: train (or reuse) >= 3 seeds, evaluate, render, report.

    python -m experiments.reproduce [--quick] [--out DIR] [--runs DIR] [--seeds 0,1,2]
                                    [--episodes N] [--heldout SPEC] [--config NAME] [key=value ...]

Writes DIR/results.md (default DIR = docs) and its figures and data under DIR/results/:
  table1.csv            Table 1 side by side: paper ground / mud, ours ground / mud (the policy's
                        mean output per terrain over the eval episodes, mean and sd over seeds)
  training.png          Fig. 9-11 analogues (pre-training loss, reward and max Q per episode), all seeds
  strip_<gait>.png      Fig. 12 / 13 analogues: rendered snapshots of the fixed gait and the policy
  <gait>.gif            the same rollouts animated (one frame per control step)
  joints.png            Fig. 14 analogue: body joints and cumulative limb angles, fixed vs adapted
  outcomes.png, heldout_<axis>.png, results.json (every figure in the tables), stages/*.json
--runs DIR holds the training runs (DIR/seed-<s>, default runs/reproduce): finished seeds are reused,
a stopped one resumed (`trainer.train_seeds`); a finished run whose config differs from the one
asked for is refused. Every evaluation stage is saved under DIR/results/stages/ as it finishes and
reused by a re-run with the same inputs, so an interrupted run loses at most the stage in progress.
--heldout "mud_friction=0.15,0.6;mud_start=1.5,2.5": terrain values the policy was not trained on
(each a separate condition; the training uses one terrain, the config's).
--quick: the smoke config, 3 seeds of a few steps, 4 episodes, one held-out condition, small
frames: the whole pipeline in a few minutes (tests/test_reproduce.py).
Without an OpenGL library the rendered figures are skipped with a one-line message and everything
else is written.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import sys
import time

import numpy as np

# Held-out mud of course v3 where the best fixed gait changes (docs/terrain.md, "Sensitivity"): a lower
# critical speed liquefies the mud under slower feet (drive 2.6 leaves the band at 0.45-0.50), a
# lower friction loosens the intact mud's grip (drive 2.6 at 0.9); a longer and a shorter mud stretch.
DEFAULT_HELDOUT = "mud_critical_speed=0.45,0.65;mud_friction=0.8,1.2;mud_start=1.5,2.5"
QUICK_HELDOUT = "mud_friction=0.6"

HELDOUT_FIXED = ("paper_ground", "paper_mud", "paper_switch")
"""Fixed gaits of the held-out tables (beside the policy): both Table 1 columns held fixed and
Table 1's terrain switch (the best switch is left out there to keep the full run within 90 min)."""


def parse_heldout(spec: str) -> list[tuple[str, float]]:
    """'a=1,2;b=3' -> [("a", 1.0), ("a", 2.0), ("b", 3.0)]; raises ValueError naming the part."""
    out = []
    for part in (p.strip() for p in spec.split(";")):
        if not part:
            continue
        name, sep, vals = part.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--heldout: {part!r}: expected name=v1,v2 (e.g. mud_friction=0.15,0.6)")
        try:
            values = [float(v) for v in vals.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--heldout: {part!r}: the values must be numbers") from None
        if not values:
            raise ValueError(f"--heldout: {part!r}: no values")
        out += [(name.strip(), v) for v in values]
    return out


def check_runs(cfg, runs_dir: pathlib.Path, seeds) -> None:
    """Refuse a finished run whose config differs from `cfg` (other than its seed)."""
    from salamander_mjx.learners.ddpg import trainer

    for s in seeds:
        trainer.check_run(cfg, runs_dir / f"seed-{s}")


def _trace_json(tr: dict) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in tr.items()}


def _trace_np(tr: dict) -> dict:
    return {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in tr.items()}


def machine() -> dict:
    import jax
    import mujoco

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "devices": [str(d) for d in jax.devices()],
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }


def main(argv=None) -> int:
    # Before anything imports mujoco (salamander_mjx does, and experiments._setup imports it):
    # MuJoCo picks its OpenGL platform at its first import, headless EGL for the rendered figures.
    os.environ.setdefault("MUJOCO_GL", "egl")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="toy size, the whole pipeline in minutes")
    ap.add_argument("--out", default="docs", help="where results.md and results/ go (default docs)")
    ap.add_argument(
        "--runs", default=None, help="training runs (default runs/reproduce, runs/reproduce-quick)"
    )
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds (>= 3 for the report)")
    ap.add_argument("--episodes", type=int, default=None, help="eval episodes per row (default 128; quick 4)")
    ap.add_argument("--heldout", default=None, help=f"held-out terrain (default {DEFAULT_HELDOUT!r})")
    ap.add_argument("--config", default=None, help="training config (default: default; quick: smoke)")
    ap.add_argument("--no-render", action="store_true", help="skip the rendered figures")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. terrain.mud_friction=0.3")
    from experiments._setup import add_distributed_args

    add_distributed_args(ap)
    args = ap.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--seeds is {args.seeds!r}; expected comma-separated integers, e.g. 0,1,2")
    episodes = args.episodes if args.episodes is not None else (4 if args.quick else 128)
    if episodes < 1:
        ap.error(f"--episodes is {episodes}; expected a positive count")
    try:
        heldout = parse_heldout(args.heldout or (QUICK_HELDOUT if args.quick else DEFAULT_HELDOUT))
    except ValueError as e:
        ap.error(str(e))
    from experiments import _setup

    if not _setup.start(args):
        return 2
    cfg = _setup.cli_config(args.config or ("smoke" if args.quick else "default"), args.overrides)
    if cfg is None:
        return 2
    from salamander_mjx import report

    try:
        for name, value in heldout:
            report.check_terrain(cfg, {name: value})
        return run(args, cfg, seeds, episodes, heldout)
    except Exception as e:  # noqa: BLE001  (a peer's death or a ValueError: one line; else raised)
        return _setup.command_error(e)


def run(args, cfg, seeds, episodes: int, heldout) -> int:
    from salamander_mjx import analysis, plots, render, report, rundir
    from salamander_mjx.learners.ddpg import trainer
    from salamander_mjx import config as C

    from salamander_mjx.runtime import is_writer

    writer = is_writer()  # over several processes: every process computes, process 0 writes and prints
    say = print if writer else (lambda *a, **k: None)
    t0 = time.perf_counter()
    out = pathlib.Path(args.out)
    res_dir = out / "results"
    if writer:
        res_dir.mkdir(parents=True, exist_ok=True)
    runs_dir = pathlib.Path(args.runs or ("runs/reproduce-quick" if args.quick else "runs/reproduce"))
    check_runs(cfg, runs_dir, seeds)
    t = time.perf_counter()
    summary = trainer.train_seeds(cfg, runs_dir, seeds, progress=writer and not args.quick, log=say)
    if summary is None:
        print("stopped: the training checkpoint is saved; re-run the same command to resume", file=sys.stderr)
        return 1
    train_wall = time.perf_counter() - t
    runs = [runs_dir / f"seed-{s}" for s in seeds]
    cfg_eval = C.from_dict({**C.to_dict(cfg), "seed": 0})  # the eval starts: key i of PRNGKey(0)
    stages = rundir.Stages(
        res_dir,
        writes=writer,
        inputs={
            "config": C.core_dict(cfg_eval),
            "episodes": episodes,
            "runs": [str(r) for r in runs],
            "checkpoints": [str(rundir.RunDir(r).latest_checkpoint()) for r in runs],
        },
    )
    say(f"training: {len(runs)} runs ready in {train_wall:.0f} s ({runs_dir})")

    course = stages.get("course", lambda: report.outcomes(cfg_eval, runs, episodes))
    pol_row = next(r for r in course if r["name"] == "policy")
    t1 = report.table1(pol_row)
    say(_rows_text("trained course", course))
    held = {}
    for name, value in heldout:
        key = f"heldout_{name}_{value:g}"
        held[(name, value)] = stages.get(
            key, lambda n=name, v=value: report.outcomes(cfg_eval, runs, episodes, HELDOUT_FIXED, {n: v})
        )
        say(_rows_text(f"held-out {name}={value:g}", held[(name, value)]))

    duration = cfg.task.episode_length_s
    gaits = {"paper_ground": "paper_ground", "policy": str(runs[0])}
    traces = {
        g: _trace_np(stages.get(f"trace_{g}", lambda c=c: _trace_json(analysis.trace(cfg_eval, c, duration))))
        for g, c in gaits.items()
    }
    if not writer:  # the rest (figures, rendering, tables) is process 0's, on the host
        return 0
    traces["paper_ground"]["controller"] = "PAPER_GROUND (fixed)"
    traces["policy"]["controller"] = f"DDPG policy, seed {seeds[0]}"

    figs = {
        "training.png": plots.seeds_training({f"seed {s}": rundir.load_run(r) for s, r in zip(seeds, runs)}),
        "outcomes.png": plots.outcome_success(course, "trained course"),
        "joints.png": plots.joint_traces_compare([traces["paper_ground"], traces["policy"]], cfg),
    }
    for name in dict.fromkeys(n for n, _ in heldout):
        trained = [r for r in course if r["name"] in (*HELDOUT_FIXED, "policy")]
        pts = [(getattr(cfg.terrain, name), trained, True)]
        pts += [(v, rows, False) for (n, v), rows in held.items() if n == name]
        figs[f"heldout_{name}.png"] = plots.heldout_success(name, pts)
    plots.save(figs, res_dir)
    _write_csv(res_dir / "table1.csv", t1)

    rendered = "skipped (--no-render)" if args.no_render else render.available()
    if rendered is None:
        size = (96, 128) if args.quick else (240, 320)
        for g, tr in traces.items():
            idx = np.linspace(0, len(tr["time"]) - 1, 6).round().astype(int)
            fr = render.frames(cfg, tr["qpos"], idx, *size)
            render.save_strip(fr, res_dir / f"strip_{g}.png", [f"t = {tr['time'][i]:.0f} s" for i in idx])
            render.save_gif(
                render.frames(cfg, tr["qpos"], range(len(tr["time"])), *size), res_dir / f"{g}.gif"
            )
    else:
        print(f"rendering: {rendered}; the other figures and tables are written")

    results = {
        "command": " ".join(["python -m experiments.reproduce", *args.argv]),
        "machine": machine(),
        "episodes": episodes,
        "seeds": seeds,
        "runs": [str(r) for r in runs],
        "training_summary": summary,
        "course": course,
        "table1": t1,
        "heldout": [{"name": n, "value": v, "rows": rows} for (n, v), rows in held.items()],
        "rendered": rendered is None,
        "render_note": rendered,
        "stage_wall_s": {"training": train_wall, **stages.timings},
        "wall_s": time.perf_counter() - t0,
    }
    rundir.save_json(res_dir / "results.json", results)
    md = out / "results.md"
    md.write_text(
        markdown(results, cfg, res_dir.relative_to(out) if res_dir.is_relative_to(out) else res_dir)
    )
    print(f"wrote {md} and {res_dir}/ in {results['wall_s']:.0f} s")
    return 0


def _write_csv(path: pathlib.Path, rows: list[dict]) -> None:
    import csv

    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _rows_text(title: str, rows: list[dict]) -> str:
    lines = [f"{title}:"]
    for r in rows:
        lines.append(
            f"  {r['label']:<46} success {r['success']:.3f} +- {r['success_se']:.3f} ({r['episodes']} ep.), "
            f"mud speed {_f(r['speed_mud'])} m/s"
        )
    return "\n".join(lines)


def _f(x, fmt="{:.3f}") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)


def _outcome_table(rows: list[dict]) -> list[str]:
    head = (
        "| gait | success (s.e.) | per seed | time to target [s] | progress [m] | speed ground / mud [m/s] "
        "| upside down | exploded | left sideways | out of time |"
    )
    out = [head, "| " + " | ".join(["---"] * 10) + " |"]
    for r in rows:
        seeds = ", ".join(f"{x:.2f}" for x in r["per_seed_success"]) if r.get("per_seed_success") else "-"
        out.append(
            f"| {r['label']} | {r['success']:.3f} ({r['success_se']:.3f}), n={r['episodes']} | {seeds} | "
            f"{_f(r['time_to_target_s'], '{:.1f}')} | {_f(r['progress_m'], '{:.2f}')} | "
            f"{_f(r['speed_ground'])} / {_f(r['speed_mud'])} | {r['upside_down']:.3f} | "
            f"{r['exploded']:.3f} | "
            f"{r['left_side']:.3f} | {r['time_limit']:.3f} |"
        )
    return out


def markdown(res: dict, cfg, fig_dir) -> str:
    """docs/results.md from the results dict (every figure from this run)."""
    fig = lambda name: f"{fig_dir}/{name}"  # noqa: E731
    by = {r["name"]: r for r in res["course"]}
    m = res["machine"]
    L = [
        "# Results: the paper's evidence, reproduced in MuJoCo",
        "",
        f"Generated by `{res['command'].strip()}` on {m['processor']}, "
        f"{m['cpu_count']} cores ({m['platform']}; jax {m['jax']}, mujoco {m['mujoco']}; {m['date']}). "
        f"Seeds {', '.join(map(str, res['seeds']))} of the training run "
        "(`python -m experiments.train`), "
        f"{res['episodes']} evaluation episodes per row (random CPG starts, key i of PRNGKey(0); the fixed "
        "gaits and every seed's policy on the same starts on the trained course). Success = the girdle "
        f"reached y = {cfg.task.target_distance:g} m within {cfg.task.episode_length_s:g} s; s.e. = "
        "sqrt(p (1 - p) / n). " + _backend_words(cfg) + " " + _timing_words(res),
        "",
        "## Summary",
        *_summary(res, cfg),
        "",
        "## Outcome on the trained course",
        f"Firm ground, then mud from y = {cfg.terrain.mud_start:g} m (friction {cfg.terrain.mud_friction:g}, "
        f"depth {cfg.terrain.mud_depth:g} m, foot resistance {cfg.terrain.mud_drag_foot:g} N s/m).",
        "",
        *_outcome_table(res["course"]),
        "",
        f"![success on the trained course]({fig('outcomes.png')})",
        "",
        _verdict(by),
        "",
        "## Table 1 side by side",
        "Ours: the policy's mean output per terrain over the evaluation episodes (mean, and sd over "
        "seeds); a change counts when it exceeds 1 % of the parameter's range.",
        "",
        "| parameter | paper ground | paper mud | ours ground | ours mud | same direction as the paper |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in res["table1"]:
        L.append(
            f"| {r['name']} | {r['paper_ground']:.3g} | {r['paper_mud']:.3g} | "
            f"{_f(r['ours_ground'], '{:.3g}')} ({_f(r['ours_ground_sd'], '{:.2g}')}) | "
            f"{_f(r['ours_mud'], '{:.3g}')} ({_f(r['ours_mud_sd'], '{:.2g}')}) "
            f"| {r['agrees']} |"
        )
    changed = [r for r in res["table1"] if r["agrees"] != "paper: no change"]
    agree = [r["name"] for r in changed if r["agrees"].startswith("yes")]
    L += [
        "",
        f"Of the {len(changed)} parameters the paper changes from ground to mud, ours changes "
        f"{len(agree)} in the same direction ({', '.join(agree) or 'none'}).",
        "",
        "## Training (Fig. 9-11 analogues)",
        f"![training curves]({fig('training.png')})",
        "",
        "## The robot (Fig. 12-13 analogues)",
    ]
    if res["rendered"]:
        L += [
            "Rendered headless with MuJoCo's renderer (EGL) from the recorded states of one episode "
            "(start key 0, the same for both; the policy is seed "
            f"{res['seeds'][0]}'s): mud brown and translucent, the target a green post. The animations "
            "show one frame per 1 s control step.",
            "",
            f"Fixed PAPER_GROUND: ![fixed gait]({fig('strip_paper_ground.png')})",
            "",
            f"DDPG policy: ![adapted gait]({fig('strip_policy.png')})",
            "",
            f"Animations: [fixed]({fig('paper_ground.gif')}), [policy]({fig('policy.gif')}).",
        ]
    else:
        L.append(f"Not rendered: {res['render_note']}.")
    L += [
        "",
        "## Joints (Fig. 14 analogue)",
        "The same two episodes, sampled at the end of every 1 s control step: the body joints "
        "(about 0.6 Hz) are aliased at that rate; the cumulative limb angles show how fast each limb "
        "turns before and after the girdle enters the mud.",
        "",
        f"![joint traces]({fig('joints.png')})",
        "",
        "## Held-out mud",
        "Terrain values the policy never saw (training uses one terrain, the config's). The policy's "
        "row pools the seeds (each on its own starts).",
        "",
    ]
    for h in res["heldout"]:
        L += [f"### {h['name']} = {h['value']:g} (trained: {getattr(cfg.terrain, h['name']):g})", ""]
        L += _outcome_table(h["rows"]) + [""]
    for name in dict.fromkeys(h["name"] for h in res["heldout"]):
        L.append(f"![held-out {name}]({fig(f'heldout_{name}.png')})")
    return "\n".join(L) + "\n"


def _beats(pol: dict, ref: dict) -> tuple[str, float, float]:
    """'beats' / 'loses to' / 'is level with' (a difference beyond 2 s.e.), the difference, its s.e."""
    d = pol["success"] - ref["success"]
    se = float(np.hypot(pol["success_se"], ref["success_se"]))
    return ("beats" if d > 2 * se else ("loses to" if d < -2 * se else "is level with")), d, se


def _summary(res: dict, cfg) -> list[str]:
    """Where ours agrees with the paper and where it does not, from the figures of this run."""
    by = {r["name"]: r for r in res["course"]}
    pol, g = by["policy"], by["paper_ground"]
    i = [r["name"] for r in res["table1"]].index("drive")
    drive = res["table1"][i]
    changed = [r for r in res["table1"] if r["agrees"] != "paper: no change"]
    agree = [r for r in changed if r["agrees"].startswith("yes")]
    both = {
        f"{h['name']} = {h['value']:g}": all(
            _beats(h["rows"][-1], r)[0] == "beats"
            for r in h["rows"]
            if r["name"] in ("paper_ground", "paper_mud")
        )
        for h in res["heldout"]
    }
    lines = [
        f"- **Does the fixed ground gait stall in mud?** (paper: yes) PAPER_GROUND reaches the target in "
        f"{g['success']:.2f} of {g['episodes']} episodes; its forward speed drops from "
        f"{_f(g['speed_ground'])} m/s on ground to {_f(g['speed_mud'])} m/s in mud.",
        f"- **Does the policy lower its drive in mud?** (paper: 3.01 -> 2.49) Ours: "
        f"{_f(drive['ours_ground'], '{:.2f}')} on ground -> {_f(drive['ours_mud'], '{:.2f}')} in mud (mean "
        f"over seeds; sd {_f(drive['ours_ground_sd'], '{:.2f}')} / {_f(drive['ours_mud_sd'], '{:.2f}')}): "
        f"{_drive_words(drive)}.",
        f"- **Table 1's other changes**: of the {len(changed)} parameters the paper changes, ours changes "
        f"{len(agree)} the same way (table below).",
    ]
    for name in ("paper_ground", "paper_mud", "paper_switch", "best_switch"):
        if name in by:
            word, d, se = _beats(pol, by[name])
            ref = by[name]
            lines.append(
                f"- The policy ({pol['success']:.2f}) **{word}** {ref['label']} ({ref['success']:.2f}): "
                f"difference {d:+.2f} +- {se:.2f}."
            )
    if both:
        won = [k for k, v in both.items() if v]
        lines.append(
            f"- **Held-out mud**: the policy beats both fixed Table 1 gaits (beyond 2 s.e.) in {len(won)} of "
            f"{len(both)} held-out conditions ({', '.join(won) or 'none'})."
        )
    return lines


def _backend_words(cfg) -> str:
    """Which physics ran the training and the evaluations (`sim.backend`)."""
    what = {"c": "C MuJoCo's batched stepping, the CPU default", "mjx": "MJX, MuJoCo XLA"}
    return f"Physics: `sim.backend={cfg.sim.backend}` ({what.get(cfg.sim.backend, cfg.sim.backend)})."


def _timing_words(res: dict) -> str:
    """How long the stages took (saved with each stage, so a re-run that reuses them reports them)."""
    st = dict(res["stage_wall_s"])
    st.pop("training", None)
    per = res["training_summary"].get("per_seed", {})
    train = [v.get("wall_time_s") for v in per.values() if v.get("wall_time_s")]
    words = f"The evaluation stages took {sum(st.values()) / 60:.0f} min in all"
    if train:
        words += f"; training took {min(train) / 60:.0f}-{max(train) / 60:.0f} min a seed"
    return words + " (results/results.json: stage_wall_s, training_summary)."


def _drive_words(drive: dict) -> str:
    paper = drive["paper_mud"] - drive["paper_ground"]
    if drive["ours_mud"] is None or drive["ours_ground"] is None:
        return "not measured (a terrain the policy never saw)"
    ours = drive["ours_mud"] - drive["ours_ground"]
    if not np.isfinite(ours) or abs(ours) < 0.01:
        return "no change"
    if np.sign(ours) != np.sign(paper):
        return "the opposite direction"
    return f"the same direction, {abs(ours) / abs(paper):.0%} of the paper's step"


def _verdict(by: dict) -> str:
    pol = by["policy"]

    def cmp(name):
        r = by.get(name)
        if r is None:
            return None
        word, d, se = _beats(pol, r)
        return (
            f"{word} {r['label']} ({pol['success']:.2f} vs {r['success']:.2f}, "
            f"difference {d:+.2f} +- {se:.2f})"
        )

    parts = [c for c in (cmp(n) for n in ("paper_ground", "paper_mud", "paper_switch", "best_switch")) if c]
    return "The policy " + "; ".join(parts) + " (beats / loses: a difference beyond 2 s.e.)."


if __name__ == "__main__":
    sys.exit(main())
