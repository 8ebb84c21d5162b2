"""The paper's evidence from trained runs: outcome tables, Table 1 side by side, held-out mud.

    rows = report.outcomes(cfg, runs, episodes=128)                          # the trained course
    rows = report.outcomes(cfg, runs, 128, terrain={"mud_friction": 0.6})     # held-out mud
    t1 = report.table1(rows)                                                 # ours vs the paper

`runs` are one configuration's seeds: each a `policy.Policy` (any learner's final policy) or a
DDPG training run directory (its latest actor). The fixed gaits are
evaluated once on `episodes` starts; every run's actor on its own block of starts (the same starts
for every seed on the trained course, `episodes` each; pooled to `episodes` in all elsewhere), so
every row of a table rests on at least `episodes` episodes. Everything is deterministic: the starts
are drawn from `cfg.seed` (`evaluation.evaluate`). `experiments/reproduce.py` writes the tables,
figures and docs/results.md from these functions.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from salamander_mjx import cpg, evaluation, policy, rollout, rundir, sweeps
from salamander_mjx.config import Config

FIXED = ("paper_ground", "paper_mud", "paper_switch", "best_switch")
"""The fixed gaits of the outcome table (`policy.load` names)."""

LABELS = {
    "paper_ground": "PAPER_GROUND (Table 1 ground, fixed)",
    "paper_mud": "PAPER_MUD (Table 1 mud, fixed)",
    "paper_switch": "Table 1 switch (PAPER_GROUND -> PAPER_MUD)",
    "best_switch": f"best fixed switch (drive {policy.BEST_SWITCH_MUD_DRIVE:g} in mud)",
    "policy": "DDPG policy (ours)",
}

ROW_FIELDS = (
    "success",
    "success_se",
    "episodes",
    "time_to_target_s",
    "progress_m",
    "speed_ground",
    "speed_mud",
    "upside_down",
    "exploded",
    "left_side",
    "time_limit",
)
"""Columns of an outcome row: success rate and its binomial s.e., episode count, mean time to the
target over the successful episodes [s], mean progress [m], mean forward speed on each terrain kind
[m/s] (speed_ground, speed_mud and speed_K of any further kind of the env, `task.terrain_kinds`),
fractions upside down at some step, exploded (reset by the guard), left sideways, out of time."""


def row(name: str, evs: Sequence[dict]) -> dict:
    """An outcome row from one or more `evaluation.evaluate` dicts (pooled episodes)."""
    reached = np.concatenate([e["reached"] for e in evs])
    n = len(reached)
    p = float(reached.mean())

    def cat(k):
        return np.concatenate([np.asarray(e[k], np.float64) for e in evs])

    def mean_finite(x):
        x = x[np.isfinite(x)]
        return float(x.mean()) if len(x) else float("nan")

    def frac(outcome):
        return float(sum(e["outcome"][outcome] * len(e["reached"]) for e in evs) / n)

    kinds = [k[len("speed_") :] for k in evs[0] if k.startswith("speed_")]  # the env's terrain kinds
    speeds = {f"speed_{k}": mean_finite(cat(f"speed_{k}")) for k in kinds}
    params = {
        f"per_seed_params_{k}": [np.asarray(e[f"mean_params_{k}"]).tolist() for e in evs] for k in kinds
    }
    return {
        "name": name,
        "label": LABELS.get(name, name),
        "success": p,
        "success_se": evaluation.binomial_se(p, n),
        "episodes": n,
        "time_to_target_s": mean_finite(cat("time_to_target")),
        "progress_m": float(cat("progress").mean()),
        **speeds,
        "upside_down": float(cat("flipped").mean()),
        "exploded": frac("bad_state"),
        "left_side": frac("left_side"),
        "time_limit": frac("time_limit"),
        "per_seed_success": [float(e["success_rate"]) for e in evs] if len(evs) > 1 else None,
        **params,
    }


def check_terrain(cfg: Config, terrain: dict | None) -> dict:
    """Validate terrain overrides {name: scalar} (names of TerrainConfig, allowed ranges); returns
    {name: float}. Raises ValueError naming the field, the value and what is allowed."""
    out = {}
    for k, v in (terrain or {}).items():
        arr = sweeps.check_grid(cfg, {k: v})[k]
        if arr.size != 1:
            raise ValueError(f"report: terrain {k}={v!r}: expected one number")
        out[k] = float(arr[0])
    return out


def actors(runs: Sequence) -> list[policy.Policy]:
    """Each seed's policy: a `policy.Policy` as it is (any learner's), or a DDPG run directory's
    latest actor (one shared name, so every seed reuses one compiled rollout)."""
    return [r if isinstance(r, policy.Policy) else policy.actor(rundir.load_actor(r), "policy") for r in runs]


def outcomes(
    cfg: Config,
    runs: Sequence,
    episodes: int,
    fixed: Sequence[str] = FIXED,
    terrain: dict | None = None,
    pool_seeds: bool | None = None,
) -> list[dict]:
    """Outcome rows (ROW_FIELDS and per-seed figures) of the fixed gaits and the runs' policy.

    Args:
      cfg: configuration of the episodes (its seed draws the starts, its terrain is the course).
      runs: one per seed: a `policy.Policy` (any learner's final policy) or a DDPG training run
        directory (its latest actor); empty: fixed gaits only.
      episodes: episodes per fixed gait, and per row for the policy.
      fixed: names of fixed gaits (`policy.load`).
      terrain: terrain overrides {name: scalar} (held-out mud), validated.
      pool_seeds: True: the seeds share `episodes` (ceil(episodes / seeds) each, different starts
        per seed); False: `episodes` each, the same starts. Default: False without terrain
        overrides, True with them.
    Returns: one dict per row, fixed gaits first, then "policy" (pooled over seeds).
    """
    if episodes < 1:
        raise ValueError(f"report: episodes={episodes!r}: expected a positive count")
    tv = check_terrain(cfg, terrain)
    rows = []
    if fixed:
        evs = evaluation.evaluate(cfg, [policy.load(f) for f in fixed], episodes, terrain_values=tv)
        rows += [row(f, [e]) for f, e in zip(fixed, evs)]
    if runs:
        pool = bool(tv) if pool_seeds is None else pool_seeds
        if pool and len(runs) > 1:
            evs = _distinct_starts(cfg, runs, math.ceil(episodes / len(runs)), tv)
        else:
            evs = evaluation.evaluate(cfg, actors(runs), episodes, terrain_values=tv)
            evs = [evs] if isinstance(evs, dict) else evs
        rows.append(row("policy", evs))
    return rows


def _distinct_starts(cfg: Config, runs, per: int, tv: dict) -> list[dict]:
    """Each run's actor on its own `per` starts (drawn from seed cfg.seed + 1 + s); one env, so
    every seed reuses one compiled rollout."""
    import dataclasses

    env = rollout.env_for(cfg)
    out = []
    for s, pol in enumerate(actors(runs)):
        c = dataclasses.replace(cfg, seed=cfg.seed + 1 + s)
        out.append(evaluation.evaluate(c, pol, per, env=env, terrain_values=tv))
    return out


def _mean_sd(x: np.ndarray) -> tuple[float, float]:
    """Mean and sd over the finite entries (nan, nan if none)."""
    x = x[np.isfinite(x)]
    return (float(x.mean()), float(x.std())) if len(x) else (float("nan"), float("nan"))


def table1(policy_row: dict) -> list[dict]:
    """Table 1 side by side: for each of the 26 CPG parameters, the paper's ground and mud values,
    ours (the policy's mean output per terrain over the eval episodes: mean and spread over seeds)
    and whether the ground-to-mud change agrees in direction with the paper's.

    `policy_row` is the "policy" row of `outcomes` on the trained course."""

    def seeds(key):  # [seeds, 26]; None (JSON) or NaN where a seed never saw that terrain
        rows = [[np.nan if v is None else v for v in r] for r in policy_row[key]]
        return np.array(rows, np.float64)

    g, m = seeds("per_seed_params_ground"), seeds("per_seed_params_mud")
    out = []
    for i, name in enumerate(cpg.PARAM_NAMES):
        pg, pm = float(cpg.PAPER_GROUND[i]), float(cpg.PAPER_MUD[i])
        (og, sg), (om, sm_) = _mean_sd(g[:, i]), _mean_sd(m[:, i])
        d_paper = pm - pg
        d_ours = m[:, i] - g[:, i]
        span = float(cpg.PARAM_HIGH[i] - cpg.PARAM_LOW[i])
        tol = 0.01 * span  # a change under 1 % of the parameter's range counts as none
        if abs(d_paper) <= tol:
            agree = "paper: no change"
        elif (
            np.all(np.isfinite(d_ours))
            and np.all(np.sign(d_ours) == np.sign(d_paper))
            and np.all(np.abs(d_ours) > tol)
        ):
            agree = "yes (every seed)"
        elif np.isfinite(om - og) and np.sign(om - og) == np.sign(d_paper) and abs(om - og) > tol:
            agree = "yes (mean)"
        else:
            agree = "no"
        out.append(
            {
                "name": name,
                "paper_ground": pg,
                "paper_mud": pm,
                "ours_ground": og,
                "ours_ground_sd": sg,
                "ours_mud": om,
                "ours_mud_sd": sm_,
                "agrees": agree,
            }
        )
    return out
