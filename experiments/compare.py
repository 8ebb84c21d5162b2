"""Every learner side by side on one env, one physics and one budget: writes docs/comparison.md.

    python -m experiments.compare [--quick] [--out DIR] [--runs DIR] [--ddpg-runs DIR] [--seeds 0,1,2]
                                  [--episodes N] [--config NAME] [key=value ...]

Rows: every registered learner (`salamander_mjx.learners`, in registry order: DDPG, ours, the
runs of `python -m experiments.train`; SAC and PPO, Brax's own trainers on `sm.make_env`;
gradient-based adaptation of the mud gait through MJX; the random drive search baseline), then
the fixed gaits: the best fixed switch, PAPER_GROUND and the Table 1 switch. A learner added to
the registry gets its row with no edit here. Every learner runs the seeds (>= 3) on the config's
budget: `train.num_envs` parallel envs for `train.total_env_steps` env steps (the gradient method
spends what its iterations x starts x horizon cost, counted in the same env steps; its settings are
the config's `adapt` section, from `ADAPT_BUDGET` then the overrides, e.g. adapt.iterations=32).

Success: each seed's final policy on the same ceil(--episodes / seeds) starts of the course (at
least train.curve_episodes), pooled over the seeds, so a learner's row rests on >= --episodes
episodes (per-seed rates beside); DDPG's seeds and the fixed gaits on --episodes starts each (the
first of them the learners' starts; the stage experiments.reproduce saves as "course", reused when
its inputs match). Learning curves: success on `train.curve_episodes` starts at each point of the
learning curve (DDPG: its run's own curve; Brax: its checkpoints; gradient: its iterates), against
env steps and against wall-clock (the run's own clock from its start, curve evaluations excluded);
"env steps / wall-clock to 80 %" is the first curve point at >= 0.8, per seed.

Nothing is lost on an interruption: training runs live under --runs (a finished run is reused, a
Brax run restarts), and every evaluation is saved as it finishes under <out>/comparison/stages,
keyed by its inputs (`rundir.Stages`): re-running the same command resumes.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np

from experiments._setup import cli_config, set_cpu_devices, setup_jax

FIXED = ("best_switch", "paper_ground", "paper_switch")
TARGET = 0.8
HALF = 0.5  # the verdict's fallback threshold when no learner reaches TARGET
ADAPT_BUDGET = {
    "quick": ("adapt.iterations=2", "adapt.horizon_s=0.3", "adapt.starts=2"),
    "full": ("adapt.iterations=16", "adapt.horizon_s=3.0", "adapt.starts=4"),
}
"""The gradient method's budget in the comparison, applied before the user's overrides (which win):
16 iterations of 4 starts x 3 s (a few minutes), where `experiments.gradient_adapt` runs the
config's own `adapt` defaults; --quick: a toy size."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="toy size (smoke config): the whole pipeline")
    ap.add_argument("--out", default="docs", help="where comparison.md and comparison/ go (default docs)")
    ap.add_argument("--runs", default=None, help="Brax and gradient runs (default runs/compare[-quick])")
    ap.add_argument("--ddpg-runs", default=None, help="DDPG runs, one seed-K each (default <runs>/ddpg)")
    ap.add_argument("--seeds", default=None, help="seeds of every learner (default 0,1,2; quick 0)")
    ap.add_argument("--episodes", type=int, default=None, help="final eval episodes per seed (default 128)")
    ap.add_argument(
        "--train-only",
        default=None,
        help="train (or finish) only these learners' runs and stop, e.g. gradient or sac,ppo: "
        "separate processes can train different learners at once, the full command then reuses them",
    )
    ap.add_argument("--config", default=None, help="config (default: default; quick: smoke)")
    ap.add_argument(
        "overrides", nargs="*", help="config overrides, e.g. terrain.mud_friction=0.3 adapt.iterations=32"
    )
    args = ap.parse_args(argv)
    args.argv = list(argv if argv is not None else sys.argv[1:])
    args.seeds = args.seeds or ("0" if args.quick else "0,1,2")
    try:
        seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--seeds is {args.seeds!r}; expected comma-separated integers, e.g. 0,1,2")
    if not seeds or len(set(seeds)) != len(seeds):
        ap.error(f"--seeds is {args.seeds!r}; expected distinct seeds")
    only = [x.strip() for x in (args.train_only or "").split(",") if x.strip()]
    episodes = args.episodes if args.episodes is not None else (4 if args.quick else 128)
    if episodes < 1:
        ap.error(f"--episodes is {episodes}; expected a positive count")
    set_cpu_devices()
    setup_jax()
    from salamander_mjx import learners
    from salamander_mjx.config import DIFFERENTIABLE  # the differentiable mode's overrides

    bad = [x for x in only if x not in learners.names()]
    if bad:
        ap.error(f"--train-only: {bad[0]!r} is not a learner; allowed {', '.join(learners.names())}")
    args.train_only = only
    name = args.config or ("smoke" if args.quick else "default")
    overrides = [*ADAPT_BUDGET["quick" if args.quick else "full"], *args.overrides]
    cfg = cli_config(name, overrides)
    grad_cfg = cli_config(name, [*DIFFERENTIABLE, *overrides])
    if cfg is None or grad_cfg is None:
        return 2
    return run(args, cfg, grad_cfg, seeds, episodes)


def _first_at(points: list[dict], key: str, target: float = TARGET) -> float | None:
    """`key` of the first curve point with success >= target (None: not reached)."""
    for p in points:
        if p["success"] >= target:
            return p[key]
    return None


def run(args, cfg, grad_cfg, seeds, episodes: int) -> int:
    from salamander_mjx import learners as L
    from salamander_mjx import plots, rundir

    t0 = time.perf_counter()
    out = pathlib.Path(args.out)
    res_dir = out / "comparison"
    res_dir.mkdir(parents=True, exist_ok=True)
    runs = pathlib.Path(args.runs or ("runs/compare-quick" if args.quick else "runs/compare"))
    ddpg_dir = pathlib.Path(args.ddpg_runs) if args.ddpg_runs else runs / "ddpg"
    names = L.names()
    made = {n: L.make(n, cfg, **_learner_settings(n, grad_cfg)) for n in names}
    dirs = {n: [(ddpg_dir if n == "ddpg" else runs / n) / f"seed-{s}" for s in seeds] for n in names}
    t_train = time.perf_counter()
    stopped = _train(args, made, dirs, seeds)
    if stopped is not None:
        return stopped
    train_wall_s = time.perf_counter() - t_train

    rows, curves, timings, per_seed = _evaluate_learners(cfg, made, dirs, episodes, res_dir)
    budget = {n: [made[n].budget(d) for d in dirs[n]] for n in names}
    labels = {n: made[n].label for n in names}
    table = [_learner_row(n, labels[n], rows[n], curves[n], budget[n]) for n in names]
    table += [_fixed_row(rows[f]) for f in FIXED]
    figs = {
        "curves.png": plots.compare_curves(curves, labels, [rows[f] for f in FIXED], TARGET),
        "success.png": plots.outcome_success(
            [rows[k] | {"label": labels[k]} for k in names] + [rows[f] for f in FIXED],
            "every learner, same course",
        ),
    }
    plots.save(figs, res_dir)
    import brax

    from experiments.reproduce import machine

    result = {
        "command": " ".join(["python -m experiments.compare", *args.argv]),
        "machine": machine(),
        "brax_version": brax.__version__,
        "seeds": seeds,
        "episodes": episodes,
        "learner_episodes": per_seed,
        "curve_episodes": cfg.train.curve_episodes,
        "budget_env_steps": cfg.train.total_env_steps,
        "num_envs": cfg.train.num_envs,
        "settings": {n: made[n].settings() for n in names},
        "descriptions": {n: made[n].describe() for n in names},
        "learners": list(names),
        "table": table,
        "curves": curves,
        "stage_wall_s": {
            **timings,
            **{f"{n}_{k}": v for n in names for k, v in made[n].stage_timings.items()},
        },
        "train_wall_s": train_wall_s,
        "wall_s": time.perf_counter() - t0,
    }
    rundir.save_json(res_dir / "comparison.json", result)
    md = out / "comparison.md"
    md.write_text(markdown(result, res_dir.relative_to(out) if res_dir.is_relative_to(out) else res_dir))
    for r in table:
        print(
            f"{r['label']:<42} success {r['success']:.3f} +- {r['success_se']:.3f}  "
            f"to 80 %: {r['to_target_words']}"
        )
    print(f"wrote {md} and {res_dir}/ in {result['wall_s']:.0f} s")
    return 0


def _train(args, made: dict, dirs: dict, seeds) -> int | None:
    """Refuse saved runs of other settings, then train learner by learner in registry order (a
    finished run is reused; DDPG resumes). Returns an exit status to stop with, or None."""
    paired = [n for n in made if made[n].paired]
    if paired != ["ddpg"]:
        raise SystemExit(
            f"error: compare evaluates one paired learner, ddpg, beside the fixed gaits; got {paired}"
        )
    try:  # before anything trains
        for n, learner in made.items():
            for s, d in zip(seeds, dirs[n]):
                learner.check(s, d)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    for n in args.train_only or made:
        for s, d in zip(seeds, dirs[n]):
            if not made[n].train(s, d, progress=not args.quick):
                print(
                    "stopped: the training checkpoint is saved; re-run the same command to resume",
                    file=sys.stderr,
                )
                return 1
    if args.train_only:
        print(f"trained {', '.join(args.train_only)} (--train-only): run without it for the comparison")
        return 0
    return None


def _evaluate_learners(cfg, made: dict, dirs: dict, episodes: int, res_dir: pathlib.Path):
    """Every learner's final policy and learning curve on the course's evaluation starts (key i of
    PRNGKey(0)), each evaluation a saved stage. DDPG's seeds (the paired learner) run beside the
    fixed gaits on `episodes` starts each (the stage experiments.reproduce saves as "course"); its
    curve is its run's own. Every other learner, learner by learner (a new learner leaves the
    others' batches and bits alone): its finals in one batched evaluation on `per_seed` starts, its
    earlier curve points in another on the first `curve_episodes` of those starts (a final's curve
    point is its first curve_episodes episodes: the same starts). Returns (rows by name, curves by
    learner, stage timings, per_seed)."""
    from salamander_mjx import config as C
    from salamander_mjx import report, rundir

    names = list(made)
    cfg_eval = C.from_dict({**C.to_dict(cfg), "seed": 0})  # the eval starts: key i of PRNGKey(0)
    ddpg_runs = dirs["ddpg"]
    inputs = {
        "config": C.core_dict(cfg_eval),
        "episodes": episodes,
        "runs": [str(r) for r in ddpg_runs],
        "checkpoints": [str(rundir.RunDir(r).latest_checkpoint()) for r in ddpg_runs],
    }
    stages = rundir.Stages(res_dir, inputs)  # the same inputs as experiments.reproduce's "course"
    course = stages.get("course", lambda: report.outcomes(cfg_eval, ddpg_runs, episodes))
    rows = {r["name"]: r for r in course}
    rows["ddpg"] = rows.pop("policy")
    rows["ddpg"]["name"] = "ddpg"
    if rows["ddpg"]["per_seed_success"] is None:  # report.row leaves it out for a single seed
        rows["ddpg"]["per_seed_success"] = [rows["ddpg"]["success"]]

    n_curve = cfg.train.curve_episodes
    per_seed = max(n_curve, math.ceil(episodes / len(ddpg_runs)))  # a learner's row pools >= episodes
    points = {n: [made[n].points(d) for d in dirs[n]] for n in names}
    others = [n for n in names if not made[n].paired]
    stages_b = rundir.Stages(
        res_dir,
        {
            "config": C.core_dict(cfg_eval),
            "episodes": episodes,
            "curve_episodes": n_curve,
            "points": {n: [[_point_key(p) for p in pts] for pts in points[n]] for n in others},
        },
    )
    curves = {n: [[_curve_dict(p) for p in pts] for pts in points[n]] for n in names if made[n].paired}
    for n in others:
        flat = [_point(n, i, p) for i, pts in enumerate(points[n]) for p in pts]
        finals = [p for p in flat if p["final"]]
        earlier = [p for p in flat if not p["final"]]
        fin = stages_b.get(
            f"{n}_final", lambda: _evaluate(finals, cfg_eval, per_seed, min(n_curve, per_seed))
        )
        mids = {}
        if earlier:
            mids = stages_b.get(f"{n}_curve", lambda: _evaluate(earlier, cfg_eval, n_curve, n_curve))
        rows[n] = fin["rows"][n] | {"name": n}
        pts = fin["points"] + mids.get("points", [])
        by_steps = lambda p: p["env_steps"]  # noqa: E731
        curves[n] = [sorted((p for p in pts if p["seed"] == i), key=by_steps) for i in range(len(ddpg_runs))]
    curves = {n: curves[n] for n in names}  # registry order
    return rows, curves, {**stages.timings, **stages_b.timings}, per_seed


def _learner_settings(name: str, grad_cfg) -> dict:
    """The command line's settings of a learner (the gradient method's differentiable config, the
    user's overrides applied after `DIFFERENTIABLE`); the others take none."""
    return {"grad_cfg": grad_cfg} if name == "gradient" else {}


def _point_key(p) -> str:
    """What identifies a learning-curve point in the stage keys: its env steps and its policy's
    parameters (a hash), so a re-trained run is evaluated again."""
    import hashlib

    import jax

    h = hashlib.sha256(f"{p.env_steps}:{p.final}:{p.success}".encode())
    if p.policy is not None:
        h.update(f"{p.policy.kind}:{p.policy.name}".encode())
        for leaf in jax.tree.leaves(p.policy.params):
            h.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
    return h.hexdigest()[:16]


def _curve_dict(p) -> dict:
    """A curve point the learner measured itself (DDPG's in-run curve)."""
    return {"env_steps": int(p.env_steps), "wall_s": float(p.wall_s), "success": float(p.success)}


def _point(learner, seed, p) -> dict:
    return {
        "learner": learner,
        "seed": seed,
        "env_steps": int(p.env_steps),
        "wall_s": float(p.wall_s),
        "policy": p.policy,
        "final": p.final,
    }


def _evaluate(points: list[dict], cfg, episodes: int, n_curve: int) -> dict:
    """Every point's policy on the same `episodes` starts (one batched rollout): each point's success
    on the first `n_curve` starts, and one row per learner pooling its points (its finals)."""
    from salamander_mjx import evaluation, report

    evs = evaluation.evaluate(cfg, [p["policy"] for p in points], episodes)
    evs = [evs] if isinstance(evs, dict) else evs
    out = [
        {k: v for k, v in p.items() if k != "policy"} | {"success": float(np.mean(e["reached"][:n_curve]))}
        for p, e in zip(points, evs)
    ]
    rows = {}
    for learner in dict.fromkeys(p["learner"] for p in points):
        mine = [e for p, e in zip(points, evs) if p["learner"] == learner]
        rows[learner] = report.row(learner, mine)
        rows[learner]["per_seed_success"] = [float(np.mean(e["reached"])) for e in mine]
    return {"points": out, "rows": rows}


def _learner_row(key: str, label: str, row: dict, curves: list, budget: list) -> dict:
    steps = [_first_at(c, "env_steps") for c in curves]
    walls = [_first_at(c, "wall_s") for c in curves]
    reached = [s for s in steps if s is not None]
    if reached:
        w = [x for x in walls if x is not None]
        words = (
            f"{len(reached)} of {len(curves)} seeds: {np.median(reached):.0f} env steps, "
            f"{np.median(w) / 60:.1f} min (median)"
        )
    else:
        words = "not reached"
    return {
        "key": key,
        "label": label,
        "success": row["success"],
        "success_se": row["success_se"],
        "episodes": row["episodes"],
        "per_seed_success": row.get("per_seed_success"),
        "progress_m": row["progress_m"],
        "exploded": row["exploded"],
        "env_steps": float(np.mean([b["env_steps"] for b in budget])),
        "wall_s": float(np.mean([b["wall_s"] for b in budget])),
        "to_target_env_steps": steps,
        "to_target_wall_s": walls,
        "to_half_env_steps": [_first_at(c, "env_steps", HALF) for c in curves],
        "to_half_wall_s": [_first_at(c, "wall_s", HALF) for c in curves],
        "to_target_words": words,
        "final_curve_success": [c[-1]["success"] if c else None for c in curves],
    }


def _fixed_row(row: dict) -> dict:
    return {
        "key": row["name"],
        "label": row["label"],
        "success": row["success"],
        "success_se": row["success_se"],
        "episodes": row["episodes"],
        "per_seed_success": None,
        "progress_m": row["progress_m"],
        "exploded": row["exploded"],
        "env_steps": 0.0,
        "wall_s": 0.0,
        "to_target_env_steps": None,
        "to_target_wall_s": None,
        "to_half_env_steps": None,
        "to_half_wall_s": None,
        "to_target_words": "fixed gait (no learning)",
        "final_curve_success": None,
    }


def _training_words(train_wall_s: float | None) -> str:
    """What the command's training step took (None: results written before it was recorded)."""
    if train_wall_s is None:
        return "its training time not recorded"
    return f"{train_wall_s / 60:.1f} min of it training the runs not found finished under --runs"


def markdown(res: dict, fig_dir) -> str:
    m = res["machine"]
    lines = [
        "# Every learner side by side",
        "",
        f"Generated by `{res['command']}` on {m['date']} "
        f"({m['cpu_count']} CPUs, jax {m['jax']}, mujoco {m['mujoco']}, "
        f"brax {res['brax_version']}): {res['wall_s'] / 60:.0f} min for this command, "
        f"{_training_words(res.get('train_wall_s'))}; its stages (evaluations, gradient runs) took "
        f"{sum(res['stage_wall_s'].values()) / 60:.0f} min when they ran (a re-run reuses finished "
        "runs and saved stages).",
        "",
        f"Same env (`sm.make_env`), same physics, same budget: {res['num_envs']} parallel envs, "
        f"{res['budget_env_steps']} env steps (1 env step = one control step of the course), "
        f"seeds {', '.join(map(str, res['seeds']))} for every learner (the `env` in `sm.make_env(cfg)`"
        " is Brax's registered `salamander`). Success: each seed's final policy on the same "
        f"{res['learner_episodes']} starts, pooled over the seeds; DDPG's seeds and the fixed gaits on "
        f"{res['episodes']} starts each, the first {res['learner_episodes']} of them the same (± binomial "
        f"s.e., episodes in brackets, per-seed rates beside). Learning curves: {res['curve_episodes']} "
        "starts per point; wall-clock is each run's own clock from its start (compilation included, "
        "curve evaluations excluded).",
        "",
        "| controller | success | per seed | progress [m] | exploded | env steps | wall-clock "
        "| to 80 % success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in res["table"]:
        per = ", ".join(f"{x:.2f}" for x in r["per_seed_success"]) if r["per_seed_success"] else ""
        steps = f"{r['env_steps']:.0f}" if r["env_steps"] else "-"
        wall = f"{r['wall_s'] / 60:.1f} min" if r["wall_s"] else "-"
        lines.append(
            f"| {r['label']} | {r['success']:.3f} ± {r['success_se']:.3f} ({r['episodes']}) | {per} | "
            f"{r['progress_m']:.2f} | {r['exploded']:.3f} | {steps} | {wall} | {r['to_target_words']} |"
        )
    lines += [
        "",
        *verdict(res["table"]),
        "",
        f"![success against env steps and wall-clock]({fig_dir}/curves.png)",
    ]
    lines += [
        "",
        f"![final success]({fig_dir}/success.png)",
        "",
        "## Settings",
        "",
        *(f"- {d}" for d in res["descriptions"].values()),
        "",
    ]
    return "\n".join(lines)


def verdict(table: list[dict]) -> list[str]:
    """Which learner wins on env steps and on wall-clock, in words, from the table."""
    learners = [r for r in table if r["key"] not in FIXED]
    fixed = [r for r in table if r["key"] in FIXED]
    best_fixed = max(fixed, key=lambda r: r["success"])

    def first(level: str, key: str):
        """The learner whose median over its seeds is first at a level, if most of its seeds got
        there: (median, seeds that got there, seeds, row), or None."""
        best = None
        for r in learners:
            vals = r[f"to_{level}_{key}"]
            got = [x for x in vals if x is not None]
            if len(got) * 2 > len(vals) and (best is None or np.median(got) < best[0]):
                best = (float(np.median(got)), len(got), len(vals), r)
        return best

    out = []
    for key, unit in (("env_steps", "env steps"), ("wall_s", "wall-clock")):
        for level, rate in (("target", TARGET), ("half", HALF)):
            hit = first(level, key)
            if hit:
                m, k, n, r = hit
                amount = f"{m:.0f} env steps" if key == "env_steps" else f"{m / 60:.1f} min"
                out.append(
                    f"- On {unit}: **{r['label']}** is first to {rate:.0%} success on the learning curve "
                    f"({amount}, median over the {k} of {n} seeds that got there)."
                )
                break
            out.append(
                f"- On {unit}: no learner reached {rate:.0%} success within the budget in most of its seeds."
            )
    top = max(learners, key=lambda r: r["success"])
    others = sorted((r for r in learners if r is not top), key=lambda r: -r["success"])
    gap = ", ".join(f"{r['label']} {r['success']:.2f} ± {r['success_se']:.2f}" for r in others)
    out.append(
        f"- Final success at the same budget: **{top['label']}** "
        f"{top['success']:.2f} ± {top['success_se']:.2f} "
        f"(then {gap}); the best fixed gait, {best_fixed['label']}, {best_fixed['success']:.2f} ± "
        f"{best_fixed['success_se']:.2f}."
    )
    return out


if __name__ == "__main__":
    sys.exit(main())
