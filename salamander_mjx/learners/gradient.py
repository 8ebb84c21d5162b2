"""Gradient-based adaptation of the mud gait through MJX (`salamander_mjx.adaptation`) as a
`Learner`: its physics is the differentiable mode (`config.DIFFERENTIABLE` on the course's config,
the user's overrides after it), its settings that config's `adapt` section; a run is one saved
stage (`rundir.Stages`: <out's parent>/stages/<out's name>.json, keyed by both)."""

from __future__ import annotations

import pathlib

import numpy as np

from salamander_mjx import adaptation, cpg, policy, rundir
from salamander_mjx import config as C
from salamander_mjx.learners import Learner, Point


class Gradient(Learner):
    name = "gradient"
    label = "gradient adaptation (MJX)"

    def __init__(self, cfg, grad_cfg: C.Config | None = None):
        """grad_cfg: the adaptation's physics and settings (its `adapt` section; default `cfg` with
        `config.DIFFERENTIABLE` applied; a caller with the user's overrides loads it as
        `load_config(name, [*DIFFERENTIABLE, *overrides])`, so that they win)."""
        super().__init__(cfg)
        if grad_cfg is None:
            grad_cfg = C.from_dict(C.apply_overrides(C.to_dict(cfg), list(C.DIFFERENTIABLE)))
        self.grad_cfg = grad_cfg
        self.acfg = grad_cfg.adapt

    def settings(self) -> dict:
        return C.to_dict(self.grad_cfg)["adapt"] | {"physics": list(C.DIFFERENTIABLE)}

    def describe(self) -> str:
        s = self.settings()
        return (
            f"Gradient adaptation (`adaptation.adapt`): Adam on z (mud gait = tanh z, from PAPER_GROUND), "
            f"{s['iterations']} iterations of {s['starts']} fresh starts x "
            f"{s['horizon_s']:g} s, mud {s['mud_start']:g} m ahead, in the differentiable "
            f"physics ({', '.join(s['physics'])}); evaluated as a terrain switch (PAPER_GROUND on "
            "ground) in the course's own physics. Its env steps are the simulated seconds of its rollouts in "
            "control steps of the course (each also costs a backward pass)."
        )

    def _stages(self, out) -> rundir.Stages:
        inputs = {"config": C.core_dict(self.grad_cfg), "adapt": C.to_dict(self.grad_cfg)["adapt"]}
        return rundir.Stages(pathlib.Path(out).parent, inputs)

    def result(self, out) -> dict:
        """The saved adaptation of the run in `out` (`adaptation.adapt`'s dict, JSON form)."""
        value = self._stages(out).saved(pathlib.Path(out).name)
        if value is None:
            raise ValueError(f"{out}: no finished gradient adaptation of these settings (train it first)")
        return value

    def train(self, seed: int, out, progress: bool = False, log=print) -> bool:
        def run():
            return adaptation.adapt(self.grad_cfg, seed=seed, log=log)

        stages = self._stages(out)
        stages.get(pathlib.Path(out).name, run)
        self.stage_timings.update(stages.timings)
        return True

    def env_steps(self, iterations: int) -> int:
        """Env steps (of the course's control step) that `iterations` iterations simulate."""
        a = self.acfg
        return int(round(iterations * a.starts * a.horizon_s / self.cfg.sim.ctrl_dt))

    def points(self, out) -> list[Point]:
        """Up to 4 evenly spaced iterates, each as a terrain switch (PAPER_GROUND on ground, the
        iterate in mud), the last final."""
        g, n = self.result(out), self.acfg.iterations
        k = max(1, min(4, n))
        its = sorted({int(round(x)) for x in np.linspace(n / k, n, k)})
        out_pts = []
        for it in its:
            h = g["history"][it - 1]
            pol = policy.by_terrain(cpg.PAPER_GROUND, h["params_after"], "gradient")
            out_pts.append(Point(self.env_steps(it), float(h["wall_s"]), pol, it == n))
        return out_pts

    def budget(self, out) -> dict:
        wall = float(self.result(out)["wall_s"])
        return {"env_steps": self.env_steps(self.acfg.iterations), "wall_s": wall}
