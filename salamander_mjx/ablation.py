"""The defaults against the paper's learning settings, one difference at a time (issue 31).

    from salamander_mjx import ablation
    cfg = ablation.config_for("gamma")              # the default with the paper's gamma (0.99)
    rows = ablation.rows(evals, curves)             # per-field figures over seeds
    text = ablation.markdown(rows, commit="abc1234")

Each entry of `FIELDS` is one difference between the default config and `configs/paper.yaml`: a
field, or a group of fields that only mean something together (the OU noise's mean, rate and
volatility on the other parameters). The paper's values are read from `configs/paper.yaml` when a
config is made, so the ablation cannot drift from the preset. A run of the ablation is the
default run with that one difference; `experiments.ablate` trains it over >= 3 seeds and writes
the table (docs/ablation.md).

`control_step` is the one difference that changes what an env step is (0.1 s instead of 1 s), so
its run keeps the default's budget in simulated time, physics substeps and gradient updates: 10x
the env steps and the warm-up steps, 10 env steps per chunk (one chunk is still 1 s of every env's
time, so the curve, checkpoints and log come at the same simulated times), and 256 / 10 updates
per env step, rounded (26: +1.6 % updates). Everything else about the paper's single env (one
env, one update per step, its 60k-step budget) is `--config paper` as a whole, not a field here.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from salamander_mjx import config as C


class Field(NamedTuple):
    """One difference between the default and the paper.

    keys: dotted config fields that take the paper's value (configs/paper.yaml).
    doc: what the difference is, in a few words (the table's second column).
    rescale: whether the run's budget is rescaled to the same simulated time (control_step only).
    """

    keys: tuple[str, ...]
    doc: str
    rescale: bool = False


FIELDS: dict[str, Field] = {
    "reward": Field(("task.reward",), "eq. (11) reward instead of the progress reward"),
    "gamma": Field(("ddpg.gamma",), "discount 0.99 (a 100-step horizon)"),
    "tau": Field(("ddpg.tau",), "target networks' soft-update rate"),
    "batch": Field(("ddpg.batch_size",), "minibatch of each update"),
    "critics": Field(("ddpg.critics",), "one critic (DDPG) instead of a clipped pair"),
    "noise": Field(
        ("ddpg.noise_mu", "ddpg.noise_beta", "ddpg.noise_sigma_other"),
        "the paper's OU noise: mean 0.3 and rate 0.5 /s on the drive (its sigma 0.1 is the default's),"
        " none on the other 25",
    ),
    "anchor": Field(("ddpg.anchor_weight",), "no anchor to the pre-trained actor"),
    "warmup": Field(("ddpg.critic_warmup_updates",), "no critic-only updates before the actor's"),
    "control_step": Field(("sim.ctrl_dt",), "0.1 s control steps (budget kept in simulated time)", True),
}
"""The differences the ablation measures, by name (the order `experiments.ablate` runs them in)."""

DEFAULT = "default"
"""The row of the unchanged default config (the reference every difference is read against)."""


def names() -> tuple[str, ...]:
    """Every row the ablation can run: the default, then `FIELDS` in order."""
    return (DEFAULT, *FIELDS)


def _get(data: dict, key: str):
    section, name = key.split(".")
    return data[section][name]


def overrides(name: str, base: C.Config | None = None, paper: C.Config | None = None) -> list[str]:
    """The `key=value` overrides that turn `base` (default: the default config) into the ablation
    row `name` (the paper's values from `paper`, default configs/paper.yaml)."""
    if name == DEFAULT:
        return []
    if name not in FIELDS:
        raise C.ConfigError(f"ablation field {name!r}: unknown; expected one of {', '.join(names())}")
    field = FIELDS[name]
    base = C.load_config("default") if base is None else base
    paper = C.load_config("paper") if paper is None else paper
    b, p = C.to_dict(base), C.to_dict(paper)
    out = [f"{k}={_get(p, k)}" for k in field.keys]
    if field.rescale:
        factor = _get(b, "sim.ctrl_dt") / _get(p, "sim.ctrl_dt")
        k = int(round(factor))
        if abs(factor - k) > 1e-9 or k < 1:
            raise C.ConfigError(
                f"ablation {name}: sim.ctrl_dt {_get(b, 'sim.ctrl_dt')} / {_get(p, 'sim.ctrl_dt')}: "
                "the default's control step must be a whole multiple of the paper's"
            )
        t = b["train"]
        out += [
            f"train.total_env_steps={t['total_env_steps'] * k}",
            f"train.steps_per_chunk={t['steps_per_chunk'] * k}",
            f"ddpg.warmup_steps={b['ddpg']['warmup_steps'] * k}",
            f"ddpg.updates_per_step={max(1, int(round(b['ddpg']['updates_per_step'] / k)))}",
        ]
    return out


def config_for(name: str, base_overrides=(), seed: int = 0) -> C.Config:
    """The ablation row `name` as a validated config: the default with `base_overrides` (e.g. a
    smaller budget for a quick run), then the paper's value of the row's fields, then `seed`."""
    base = C.load_config("default", list(base_overrides))
    return C.load_config("default", [*base_overrides, *overrides(name, base), f"seed={seed}"])


def values(name: str) -> tuple[str, str]:
    """(the default's value, the paper's value) of row `name`, as text for the table."""
    if name == DEFAULT:
        return "", ""
    b, p = C.to_dict(C.load_config("default")), C.to_dict(C.load_config("paper"))
    keys = FIELDS[name].keys
    short = lambda k: k.split(".")[1]  # noqa: E731
    return (
        ", ".join(f"{short(k)} {_get(b, k)}" for k in keys),
        ", ".join(f"{short(k)} {_get(p, k)}" for k in keys),
    )


def best_curve_point(metrics: list[dict]) -> float:
    """The best learning-curve success of a run (NaN if it has none)."""
    v = [r.get("curve_success_rate") for r in metrics]
    v = [x for x in v if x is not None and np.isfinite(x)]
    return float(max(v)) if v else float("nan")


def _drive(ev: dict, key: str) -> float:
    names_ = ev.get("param_names") or []
    params = ev.get(key)
    if not params or "drive" not in names_ or params[names_.index("drive")] is None:
        return float("nan")
    return float(params[names_.index("drive")])


def run_figures(ev: dict, metrics: list[dict]) -> dict:
    """One finished run's figures for the table, from its eval.json and metrics.jsonl rows."""
    best = best_curve_point(metrics)
    flagged = ev.get("critic_diverging_chunks") or []
    return {
        "success": float(ev["success_rate"]),
        "se": float(ev["success_se"]),
        "episodes": int(ev["eval_episodes"]),
        "paper_ground": ev.get("baseline_success_rate"),
        "pretrained": ev.get("pretrained_success_rate"),
        "drive_mud": _drive(ev, "mean_params_mud"),
        "drive_ground": _drive(ev, "mean_params_ground"),
        "flipped": ev.get("flipped_rate"),
        "best_curve": best,
        # the final policy fell more than 0.1 below its best learning-curve point
        "collapsed": bool(np.isfinite(best) and ev["success_rate"] < best - 0.1),
        "critic_flagged_chunks": len(flagged),
        "wall_min": (ev.get("wall_time_s") or float("nan")) / 60.0,
    }


AGGREGATES = ("drive_mud_mean", "drive_ground_mean", "paper_ground_mean", "pretrained_mean",
              "collapsed_seeds", "flagged_seeds")
"""A row's figures over its seeds that a record of the row (`row(recorded=...)`) can supply where
its runs' own figures are unknown (runs known only by their success, e.g. transcribed from a table)."""


def _count(runs: dict[int, dict], seeds: list[int], test) -> int | None:
    """How many seeds pass `test` (None when any seed's figure is unknown)."""
    flags = [test(runs[k]) for k in seeds]
    return None if any(f is None for f in flags) else int(sum(flags))


def row(name: str, runs: dict[int, dict], recorded: dict | None = None) -> dict:
    """The table row of ablation `name` from {seed: run_figures(...)}: per-seed figures, the mean
    and range of the success rate, the mean s.e. of the mean over seeds (binomial), mud and ground
    drive, and how many seeds collapsed or had their critic flagged.

    A figure a run does not have is None (a run known only from a record of its success); the means
    are over the seeds that have it, a count is None unless every seed has it. recorded: the row's
    own figures over exactly these seeds ({"seeds": [...], "source": text, AGGREGATES...}); each
    fills an aggregate that no seed's figures give, and `source` is kept as the row's "recorded"."""
    seeds = sorted(runs)
    s = np.array([runs[k]["success"] for k in seeds], float)
    se = np.array([runs[k]["se"] for k in seeds], float)

    def mean(key):
        v = [np.nan if runs[k].get(key) is None else runs[k][key] for k in seeds]
        v = [x for x in v if np.isfinite(x)]
        return float(np.mean(v)) if v else float("nan")

    out = {
        "name": name,
        "seeds": seeds,
        "per_seed": {str(k): runs[k] for k in seeds},
        "success_mean": float(s.mean()) if len(s) else float("nan"),
        "success_min": float(s.min()) if len(s) else float("nan"),
        "success_max": float(s.max()) if len(s) else float("nan"),
        # the binomial s.e. of the mean over seeds (the seeds' own spread is min-max beside it)
        "success_mean_se": float(np.sqrt((se**2).sum()) / len(se)) if len(se) else float("nan"),
        "drive_mud_mean": mean("drive_mud"),
        "drive_ground_mean": mean("drive_ground"),
        "paper_ground_mean": mean("paper_ground"),
        "pretrained_mean": mean("pretrained"),
        "collapsed_seeds": _count(runs, seeds, lambda f: f.get("collapsed")),
        "flagged_seeds": _count(
            runs, seeds,
            lambda f: None if f.get("critic_flagged_chunks") is None else f["critic_flagged_chunks"] > 0,
        ),
    }
    if recorded is not None and seeds and sorted(recorded.get("seeds", [])) == seeds:
        for key in AGGREGATES:
            v = out[key]
            if (v is None or not np.isfinite(v)) and recorded.get(key) is not None:
                out[key] = recorded[key]
        out["recorded"] = recorded.get("source", "")
    return out


def _f2(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.2f}"


def _n(x) -> str:
    return "-" if x is None else str(x)


def markdown(rows: list[dict], seeds_wanted: int, commit: str, command: str, pending: list[str],
             base: C.Config | None = None, notes: list[str] = (), book: str = "ablation.json") -> str:
    """docs/ablation.md: one line per row, its per-seed success with binomial s.e., the mean, the
    range, the difference from the default's mean, drives, collapses and critic flags. base: the
    row `default`'s config (the default config with the command's overrides; default: none).
    notes: paragraphs printed under the table (where figures of runs not found came from).
    book: the record of every run's figures and commit, named in the header."""
    ref = next((r for r in rows if r["name"] == DEFAULT and r["seeds"]), None)
    base = base or C.load_config("default")
    t = base.train
    lines = [
        "# The defaults against the paper's learning settings, one difference at a time",
        "",
        f"Generated by `{command}` (`salamander_mjx/ablation.py`, `experiments/ablate.py`); the runs",
        f"finished at commit {commit} or earlier with the same training arithmetic (each run's commit is",
        f"in `{book}`, beside this page). Each row is the default config (course v3, sim.backend="
        f"{base.sim.backend}, {t.num_envs} envs x {t.total_env_steps // t.num_envs}",
        "env steps) with one difference set to the paper's value (configs/paper.yaml); everything else",
        f"stays the default. {seeds_wanted} seeds per row, each evaluated on {t.eval_episodes} paired",
        "starts (the same starts for every row of a seed). Success: reached the target; (s.e.):",
        "binomial standard error",
        "of one seed's rate; mean (s.e.): over the seeds, with the binomial s.e. of that mean;",
        "min-max: the seeds' spread. Collapsed: the final policy more than 0.1 below its best",
        "learning-curve point. Critic flagged: seeds with a chunk the divergence check flagged",
        "(`trainer.critic_health`). `control_step` keeps the default's simulated time, substeps and",
        "updates (10x the env steps at 26 updates each).",
        "",
        "| row | default | paper | success per seed (s.e.) | mean (s.e.) | min-max | vs default |"
        " mud drive (ground) | collapsed | critic flagged |",
        "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        d, p = values(r["name"])
        if not r["seeds"]:
            lines.append(f"| {r['name']} | {d} | {p} | not run yet | | | | | | |")
            continue
        per = ", ".join(
            f"{k}: {_f2(v['success'])} ({_f2(v['se'])})" for k, v in r["per_seed"].items()
        )
        n = len(r["seeds"])
        part = "" if n >= seeds_wanted else f" ({n} of {seeds_wanted} seeds)"
        delta = (
            f"{r['success_mean'] - ref['success_mean']:+.2f}"
            if ref is not None and r is not ref
            else ""
        )
        lines.append(
            f"| {r['name']}{part} | {d} | {p} | {per} |"
            f" {_f2(r['success_mean'])} ({_f2(r['success_mean_se'])})"
            f" | {_f2(r['success_min'])}-{_f2(r['success_max'])} | {delta} |"
            f" {_f2(r['drive_mud_mean'])} ({_f2(r['drive_ground_mean'])}) | {_n(r['collapsed_seeds'])}/{n}"
            f" | {_n(r['flagged_seeds'])}/{n} |"
        )
    if pending:
        lines += ["", f"Not finished when this page was written: {', '.join(pending)}."]
    for note in notes:
        lines += ["", note]
    lines += [
        "",
        "PAPER_GROUND (Table 1's ground gait held fixed) and the pre-trained actor on the same starts,",
        "mean over each row's seeds: "
        + "; ".join(
            f"{r['name']} {_f2(r['paper_ground_mean'])} / {_f2(r['pretrained_mean'])}"
            for r in rows
            if r["seeds"]
        )
        + ".",
        "",
        "![success and drive per row and seed](ablation.png)",
        "",
    ]
    return "\n".join(lines)
