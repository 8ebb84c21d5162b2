"""A baseline learner: random search over the drive in mud.

Every candidate is a terrain switch (Table 1's ground column on firm ground; in mud the same 25
parameters with the candidate drive), tried from `episodes_per_drive` random starts of the course;
the final policy is the candidate that reached the target most often (ties: the larger mean
progress). It spends the config's budget: train.total_env_steps // (control steps per episode)
episodes in all, over `drives` candidates drawn uniformly from the drive's action range with the
run's seed, all tried at once in one batched rollout (the candidates' starts are drawn from the
seed + TRAINING_KEY_OFFSET, not from the evaluation's keys). Its learning curve is the best
candidate among the first k of them (k = a quarter, a half, three quarters, all), at the env steps
those k spent and that share of the batch's wall-clock.

What it shows: how much of the course a learner wins by finding one number, the mud drive, with
no model of the state at all (the best fixed switch, drive 2.0, is that number found by hand).
"""

from __future__ import annotations

import pathlib
import time

import jax
import numpy as np

from salamander_mjx import config as C
from salamander_mjx import cpg, evaluation, parallel, policy, rollout, rundir
from salamander_mjx.env import ACTION_SPEC
from salamander_mjx.learners import Learner, Point

TRAINING_KEY_OFFSET = 100_000
"""The candidates' starts are keys of PRNGKey(seed + this): a stream apart from the evaluation's
PRNGKey(0)."""


class DriveSearch(Learner):
    name = "drive_search"
    label = "random drive search (baseline)"

    def __init__(self, cfg, drives: int = 16):
        """drives: candidates (>= 1; fewer when the budget has fewer episodes)."""
        super().__init__(cfg)
        if int(drives) < 1:
            raise ValueError(f"drive_search: drives={drives!r}: allowed an integer >= 1")
        self.drives = int(drives)

    def settings(self) -> dict:
        return {"drives": self.drives}

    def describe(self) -> str:
        k, m, steps = self._shape()
        return (
            f"Random drive search (baseline, `learners.drive_search`): {k} mud drives drawn uniformly "
            f"from the drive's range, each tried as a terrain switch (PAPER_GROUND on ground) from {m} "
            f"random starts of {steps} control steps; the final policy is the one that reached the "
            "target most often."
        )

    def _shape(self) -> tuple[int, int, int]:
        """(candidates, episodes per candidate, control steps per episode) within the budget."""
        steps = max(1, int(round(self.cfg.task.episode_length_s / self.cfg.sim.ctrl_dt)))
        episodes = max(1, self.cfg.train.total_env_steps // steps)
        k = min(self.drives, episodes)
        return k, max(1, episodes // k), steps

    def check(self, seed: int, out) -> None:
        f = pathlib.Path(out) / "result.json"
        if f.is_file():
            saved = rundir.load_json(f)
            want = {"config": C.core_dict(self.cfg) | {"seed": seed}, "settings": self.settings()}
            if {"config": saved["config"], "settings": saved["settings"]} != want:
                raise ValueError(
                    f"{out} holds a drive search of another config or settings; use another --runs"
                )

    def train(self, seed: int, out, progress: bool = False, log=print) -> bool:
        out = pathlib.Path(out)
        if (out / "result.json").is_file():
            return True
        out.mkdir(parents=True, exist_ok=True)
        k, m, steps = self._shape()
        i = ACTION_SPEC.exploration
        lo, hi = float(ACTION_SPEC.low[i]), float(ACTION_SPEC.high[i])
        drives = jax.random.uniform(jax.random.PRNGKey(seed), (k,), minval=lo, maxval=hi)
        drives = np.asarray(drives, np.float64)
        cfg = C.from_dict({**C.to_dict(self.cfg), "seed": seed + TRAINING_KEY_OFFSET})
        ground = cpg.to_action(cpg.PAPER_GROUND)
        mud = np.stack([cpg.to_action(policy.with_drive(cpg.PAPER_GROUND, d)) for d in drives])
        n = k * m
        size = parallel.padded_size(n)  # one gait per env: padded like the envs (the last repeated)
        mud = np.repeat(mud, m, axis=0)
        mud = np.concatenate([mud, np.repeat(mud[-1:], size - n, axis=0)])
        gaits = np.stack([np.broadcast_to(ground, mud.shape), mud]).astype(np.float32)
        pol = policy.Policy(gaits, "by_terrain", "drive_search")
        log(f"drive_search seed {seed}: {k} drives x {m} episodes of {steps} steps")
        t0 = time.perf_counter()
        ev = evaluation.evaluate(cfg, pol, size, env=rollout.env_for(cfg))
        wall = time.perf_counter() - t0
        reached = np.asarray(ev["reached"][:n], np.float64).reshape(k, m).mean(axis=1)
        progress_m = np.asarray(ev["progress"][:n], np.float64).reshape(k, m).mean(axis=1)
        rundir.save_json(
            out / "result.json",
            {
                "config": C.core_dict(self.cfg) | {"seed": seed},
                "settings": self.settings(),
                "drives": drives,
                "success": reached,
                "progress_m": progress_m,
                "episodes_per_drive": m,
                "episode_steps": steps,
                "wall_s": wall,
            },
        )
        best = drives[_best(reached, progress_m, k)]
        log(f"drive_search seed {seed}: best drive {best:.3f} in {wall:.0f} s")
        return True

    def points(self, out) -> list[Point]:
        r = rundir.load_json(pathlib.Path(out) / "result.json")
        k, m, steps = len(r["drives"]), r["episodes_per_drive"], r["episode_steps"]
        counts = sorted({max(1, int(round(x))) for x in np.linspace(k / 4, k, min(4, k))})
        pts = []
        for n in counts:
            d = r["drives"][_best(np.asarray(r["success"]), np.asarray(r["progress_m"]), n)]
            pol = policy.by_terrain(cpg.PAPER_GROUND, policy.with_drive(cpg.PAPER_GROUND, d), "drive_search")
            pts.append(Point(n * m * steps, r["wall_s"] * n / k, pol, n == k))
        return pts

    def budget(self, out) -> dict:
        r = rundir.load_json(pathlib.Path(out) / "result.json")
        steps = len(r["drives"]) * r["episodes_per_drive"] * r["episode_steps"]
        return {"env_steps": steps, "wall_s": r["wall_s"]}


def _best(success: np.ndarray, progress_m: np.ndarray, n: int) -> int:
    """Index of the best of the first n candidates: most successes, then the largest progress."""
    return int(np.lexsort((progress_m[:n], success[:n]))[-1])
