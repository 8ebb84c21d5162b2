"""Brax's own SAC and PPO as `Learner`s, trained at DDPG's budget (`salamander_mjx.brax_agents`):
one run directory per seed (Brax's checkpoints, progress.json, done.json)."""

from __future__ import annotations

import pathlib

from salamander_mjx import brax_agents, rundir
from salamander_mjx.learners import Learner, Point, _kw


class _Brax(Learner):
    agent = ""

    networks = ""

    def settings(self) -> dict:
        return brax_agents.settings(self.agent, self.cfg)

    def describe(self) -> str:
        return f"{self.label.split(' (')[0]} (Brax `{self.agent}.train`, {self.networks}, from scratch): " + (
            _kw(self.settings()) + "."
        )

    def check(self, seed: int, out) -> None:
        """A saved run of other settings is refused (a recorded value that differs first, then a
        setting the saved run does not record)."""
        f = pathlib.Path(out) / "settings.json"
        if not f.is_file():
            return
        saved = rundir.load_json(f)["brax"]
        want = brax_agents.settings(self.agent, self.cfg, seed)
        diff = [k for k in sorted(saved) if saved[k] != want.get(k)]
        diff += [k for k in sorted(want) if k not in saved]
        if diff:
            k = diff[0]
            raise ValueError(
                f"{out} was trained with {k}={saved.get(k)!r}, this config gives {want.get(k)!r}; "
                "use another --runs or move that run away"
            )

    def train(self, seed: int, out, progress: bool = False, log=print) -> bool:
        brax_agents.train(self.agent, self.cfg, seed, out, log=log)
        return True

    def points(self, out) -> list[Point]:
        """One point per Brax checkpoint (evenly spaced in env steps), the last final."""
        prog = {p["env_steps"]: p for p in rundir.load_json(pathlib.Path(out) / "progress.json")}
        found = brax_agents.checkpoints(out)
        return [
            Point(int(steps), float(prog[steps]["elapsed_s"]), brax_agents.policy(path, self.agent.upper()),
                  j == len(found) - 1)
            for j, (steps, path) in enumerate(found)
        ]

    def budget(self, out) -> dict:
        p = rundir.load_json(pathlib.Path(out) / "progress.json")[-1]
        return {"env_steps": int(p["env_steps"]), "wall_s": float(p["elapsed_s"])}


class SAC(_Brax):
    name = "sac"
    label = "SAC (Brax)"
    agent = "sac"
    networks = "its own 256-256 networks"


class PPO(_Brax):
    name = "ppo"
    label = "PPO (Brax)"
    agent = "ppo"
    networks = "its own networks"
