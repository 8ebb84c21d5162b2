"""DDPG (ours) as a `Learner`: supervised pre-training, then DDPG (`learners.ddpg`), in the
trainer's outer loop (`learners.ddpg.trainer.train`: run directory, progress bar, learning curve, checkpoints,
resume, final evaluation)."""

from __future__ import annotations

import pathlib

import numpy as np

from salamander_mjx import config as C
from salamander_mjx import policy, rundir
from salamander_mjx.learners import Learner, Point
from salamander_mjx.learners.ddpg import trainer


class DDPG(Learner):
    name = "ddpg"
    label = "DDPG (ours)"
    paired = True

    def settings(self) -> dict:
        return C.to_dict(self.cfg)["ddpg"]

    def describe(self) -> str:
        d = self.settings()
        return (
            "DDPG (ours): the config's `ddpg` section, pre-trained on PAPER_GROUND "
            "(`python -m experiments.train`): "
            f"batch {d['batch_size']}, updates per batched env step {d['updates_per_step']}, "
            f"gamma {d['gamma']}, tau {d['tau']}, critics {d['critics']}."
        )

    def check(self, seed: int, out) -> None:
        trainer.check_run(self.cfg, out)

    def train(self, seed: int, out, progress: bool = False, log=print) -> bool:
        cfg = C.from_dict({**C.to_dict(self.cfg), "seed": int(seed)})
        return trainer.train_seed(cfg, out, progress=progress, log=log) is not None

    def points(self, out) -> list[Point]:
        """Its in-run learning curve (success of `train.curve_episodes` fixed starts, metrics.jsonl;
        wall-clock from the launch minus the earlier curve evaluations), the last point final."""
        pts, spent = [], 0.0
        for m in rundir.RunDir(out).metrics():
            if np.isfinite(m.get("curve_success_rate", np.nan)):
                steps, wall = int(m["env_steps"]), float(m["elapsed_s"]) - spent
                pts.append(Point(steps, wall, None, False, float(m["curve_success_rate"])))
                spent += float(m["curve_s"])
        final = Point(pts[-1].env_steps, pts[-1].wall_s, self.final_policy(out), True, pts[-1].success)
        return [*pts[:-1], final] if pts else [final]

    def final_policy(self, out):
        # one shared name, so every seed reuses one compiled rollout
        return policy.actor(rundir.load_actor(pathlib.Path(out)), "policy")

    def budget(self, out) -> dict:
        m = rundir.RunDir(out).metrics()
        curve = sum(float(x["curve_s"]) for x in m if np.isfinite(x.get("curve_s", np.nan)))
        return {"env_steps": int(m[-1]["env_steps"]), "wall_s": float(m[-1]["elapsed_s"]) - curve}
