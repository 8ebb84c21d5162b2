"""Whole episodes from the start line: success, outcomes, progress and the CPG parameters used.

    results = evaluation.evaluate(cfg, [policy.load("runs/my-run"), policy.load("paper_ground")], 64)

Several policies run in one batched rollout (`rollout.run`), each on the same `n_episodes` starts
(episode i starts from the same CPG phases for every policy), so their results are paired. Knows
nothing of any learner: a policy is a `policy.Policy`.
"""

from __future__ import annotations

from typing import Sequence

import jax
import numpy as np

from salamander_mjx import cpg, rollout, terrain
from salamander_mjx import env as env_lib
from salamander_mjx.config import Config
from salamander_mjx.env import SalamanderEnv
from salamander_mjx.policy import Policy

OUTCOME_KEYS = ("reached", "left_side", "behind", "bad_state", "time_limit")
"""The outcome fractions `evaluate` reports (every episode has exactly one)."""


def _record(step: rollout.Step):
    nxt = step.next
    return {
        "alive": step.alive,
        "outcome": nxt.info["outcome"],
        "params": cpg.from_action(step.action),
        "kind": env_lib.terrain_slot(step.state.obs),
        "xy": env_lib.girdle_xy(nxt.obs),
        "dy": env_lib.girdle_y(nxt.obs) - env_lib.girdle_y(step.state.obs),
        "bad": nxt.info["outcome"] == env_lib.BAD_STATE,
        "flipped": nxt.metrics["uprightness"] < 0.0,
    }


def _y0(s0):
    return env_lib.girdle_y(s0.obs)


def evaluate(
    cfg: Config,
    policies: Policy | Sequence[Policy],
    n_episodes: int,
    env: SalamanderEnv | None = None,
    terrain_values: dict | None = None,
):
    """Deterministic episodes from the start line for each policy (paired starts, one rollout).

    Args:
      cfg: configuration (its seed draws the starts: episode i resets from key i of PRNGKey(seed)).
      policies: a `Policy` or a sequence of them.
      n_episodes: episodes per policy.
      env: the env to use (default: the shared one for cfg).
      terrain_values: terrain parameters (scalars, names of `TerrainConfig`) that differ from the
        config's, e.g. {"mud_friction": 0.6}; passed to the compiled rollout as data (no recompile).
    Returns:
      one dict per policy (a single dict for a single policy): success_rate, reached [n], outcome
      (the fraction of episodes of each of OUTCOME_KEYS, from the env's `info["outcome"]`),
      flipped_rate / flipped [n] (a girdle turned upside down at some step; not an outcome of its
      own), progress [n] (y at the episode's end minus at the start [m]; an exploded episode ends
      where it was one step before its reset), time_to_target [n] [s] (nan if not reached),
      and for each terrain kind K of the env (`env.terrain_kinds`: ground, mud, ...):
      mean_params_K [26] (physical units, Table 1 order; nan if that terrain was never seen) and
      speed_K [n] (mean forward speed [m/s] over the episode's control steps that began on that
      terrain; nan if none); trace (xy [T, n, 2], drive [T, n], NaN after each episode's end).
    """
    single = isinstance(policies, Policy)
    pols = (policies,) if single else tuple(policies)
    env = env or rollout.env_for(cfg)
    n_steps = int(round(cfg.task.episode_length_s / env.dt))
    keys = jax.random.split(jax.random.PRNGKey(cfg.seed), n_episodes)
    tp = None
    if terrain_values:
        tp = terrain.TerrainParams.from_config(cfg.terrain).batched(n_episodes, **terrain_values)
    res = rollout.run(env, pols, n_steps, keys=keys, terrain_params=tp, record=_record, initial=_y0)
    out = [
        _episode_results(
            env,
            {k: v[:, i * n_episodes : (i + 1) * n_episodes] for k, v in res.records.items()},
            res.initial[i * n_episodes : (i + 1) * n_episodes],
        )
        for i in range(len(pols))
    ]
    return out[0] if single else out


def _episode_results(env: SalamanderEnv, o: dict, y0: np.ndarray) -> dict:
    """The `evaluate` dict of one policy from its records (each [T, n, ..])."""
    alive, kind = o["alive"], o["kind"]
    n = alive.shape[1]
    last = alive.sum(axis=0) - 1  # the step that ended the episode (or the last step)
    ended = o["outcome"][np.maximum(last, 0), np.arange(n)] * (last >= 0)
    ended = np.where(alive[-1] & (ended == env_lib.RUNNING), env_lib.TIME_LIMIT, ended)  # ran out of steps
    name = np.array(env_lib.OUTCOMES)[ended]
    reached = name == "reached"
    bad = name == "bad_state"
    end = np.where(bad, last - 1, last)  # an exploded env was reset to the start: one step before
    xy = o["xy"]
    end_xy = np.where(
        (end >= 0)[:, None], xy[np.maximum(end, 0), np.arange(n)], np.stack([np.zeros(n), y0], 1)
    )
    flipped = (o["flipped"] & alive).any(axis=0)

    def mean_params(mask):
        w = (mask & alive)[..., None]
        cnt = w.sum(axis=(0, 1))
        return np.where(cnt > 0, (o["params"] * w).sum(axis=(0, 1)) / np.maximum(cnt, 1), np.nan)

    def speed(mask):  # steps that began on the terrain, before the end, not an explosion's reset
        w = mask & alive & ~o["bad"]
        with np.errstate(invalid="ignore"):
            return (o["dy"] * w).sum(axis=0) / (w.sum(axis=0) * env.dt)

    drive = env.action_spec.exploration
    kinds = env.terrain_kinds
    per_kind = {f"mean_params_{k}": mean_params(kind == i) for i, k in enumerate(kinds)}
    per_kind.update({f"speed_{k}": speed(kind == i) for i, k in enumerate(kinds)})
    return {
        "success_rate": float(reached.mean()),
        "reached": reached,
        "outcome": {k: float((name == k).mean()) for k in OUTCOME_KEYS},
        "flipped_rate": float(flipped.mean()),
        "flipped": flipped,
        "progress": end_xy[:, 1] - y0,
        "time_to_target": np.where(reached, (last + 1) * env.dt, np.nan),
        **per_kind,
        "trace": {
            "xy": np.where((alive & ~(o["outcome"] == env_lib.BAD_STATE))[..., None], xy, np.nan),
            "drive": np.where(alive, o["params"][:, :, drive], np.nan),
        },
    }


def binomial_se(p: float, n: int) -> float:
    """Standard error of a success rate p measured over n episodes, sqrt(p (1 - p) / n)."""
    return float(np.sqrt(max(p * (1.0 - p), 0.0) / max(n, 1)))
