"""Every learner behind one small interface, registered by name.

    L = learners.make("sac", cfg)          # a Learner for this config (and its own settings)
    L.train(seed, out)                     # trains into run directory `out`; a finished run is reused
    L.points(out)                          # its learning curve: [Point], the last one its final policy
    L.budget(out)                          # {"env_steps", "wall_s"} the run spent

`experiments.compare` loops over `names()` and `experiments.train --learner NAME` trains any of
them. A new learner is one module with a `Learner` subclass and one line in `_BUILTIN` (or a
`register` call): nothing else changes. Built in: ddpg (ours, `learners.ddpg` and the
trainer `training`), sac and ppo (Brax's own trainers, `brax_agents`), gradient (Adam through
MJX, `adaptation`), drive_search (a baseline: random search over the mud drive, `drive_search`).

Every learner spends the config's budget (`train.total_env_steps` env steps, one env step = one
control step of the course) in its own way, and is judged on the same evaluation starts: the
learners' final policies are `policy.Policy` objects, so evaluation never needs to know which
learner made them.
"""

from __future__ import annotations

import dataclasses
import importlib
import pathlib

from salamander_mjx.config import Config
from salamander_mjx.policy import Policy


@dataclasses.dataclass(frozen=True)
class Point:
    """One point of a learner's learning curve.

    env_steps: env steps spent when the point was taken; wall_s: the run's own clock then [s]
    (compilation included, learning-curve evaluations excluded); policy: the policy at that point
    (None where the learner measured the point's success itself: DDPG's in-run curve);
    final: the run's final policy; success: the learner's own measure (None: to be evaluated)."""

    env_steps: int
    wall_s: float
    policy: Policy | None
    final: bool
    success: float | None = None


class Learner:
    """The interface (a learner subclasses it). `cfg` is the course and the budget; `settings`
    are the learner's own (e.g. the gradient method's `AdaptConfig`)."""

    name: str = ""
    label: str = ""
    paired: bool = False
    """True: its seeds' final policies are evaluated beside the fixed gaits on the course's
    `episodes` starts each (DDPG, ours); False: the seeds share `episodes` starts (ceil of
    episodes / seeds each), as the comparison's other learners."""

    def __init__(self, cfg: Config, **settings):
        if settings:
            raise ValueError(f"learner {self.name}: unknown settings {sorted(settings)}")
        self.cfg = cfg
        self.stage_timings: dict[str, float] = {}
        """Wall-clock [s] of the saved stages the learner ran or reused, by name (reports)."""

    def settings(self) -> dict:
        """The learner's own settings (JSON), beside the config in every saved stage's inputs."""
        return {}

    def describe(self) -> str:
        """One line for a report's settings list: what the learner is and how it was set."""
        return f"{self.label}: {_kw(self.settings())}."

    def check(self, seed: int, out) -> None:
        """Refuse (ValueError) a saved run in `out` made with other settings, before anything
        trains: it would be reused as if it were this config's."""

    def train(self, seed: int, out, progress: bool = False, log=print) -> bool:
        """Train seed `seed` into run directory `out` (reused when finished, resumed where the
        learner can). Returns False when a signal stopped it (what it saved is kept)."""
        raise NotImplementedError

    def points(self, out) -> list[Point]:
        """The learning curve of the run in `out`, in env-step order, the last point final."""
        raise NotImplementedError

    def budget(self, out) -> dict:
        """{"env_steps": int, "wall_s": float} the run in `out` spent (curve evaluations excluded)."""
        raise NotImplementedError

    def final_policy(self, out) -> Policy:
        """The run's final policy."""
        return [p for p in self.points(out) if p.final][-1].policy


def _kw(d: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items() if k not in ("seed", "num_eval_envs"))


_BUILTIN = {
    "ddpg": "salamander_mjx.learners.ddpg.agent:DDPG",
    "sac": "salamander_mjx.learners.brax:SAC",
    "ppo": "salamander_mjx.learners.brax:PPO",
    "gradient": "salamander_mjx.learners.gradient:Gradient",
    "drive_search": "salamander_mjx.learners.drive_search:DriveSearch",
}
_REGISTRY: dict[str, str | type] = dict(_BUILTIN)


def register(name: str, learner: str | type) -> None:
    """Add a learner: a `Learner` subclass, or "module:Class" (imported when first made)."""
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"learners.register: name={name!r}: allowed: letters, digits and _")
    _REGISTRY[name] = learner


def names() -> tuple[str, ...]:
    """The registered learners, in registration order (the comparison's row order)."""
    return tuple(_REGISTRY)


def learner_class(name: str) -> type:
    if name not in _REGISTRY:
        raise ValueError(f"learner {name!r}: not registered; allowed: {', '.join(_REGISTRY)}")
    spec = _REGISTRY[name]
    if isinstance(spec, str):
        module, _, cls = spec.partition(":")
        spec = getattr(importlib.import_module(module), cls)
    return spec


def make(name: str, cfg: Config, **settings) -> Learner:
    """The learner `name` for config `cfg` and its own `settings`; ValueError names an unknown one."""
    return learner_class(name)(cfg, **settings)


def run_dir(runs: pathlib.Path, name: str, seed: int) -> pathlib.Path:
    """Where a comparison keeps learner `name`'s run of `seed`: runs/<name>/seed-<seed>."""
    return pathlib.Path(runs) / name / f"seed-{seed}"


def train_and_evaluate(name: str, cfg: Config, out, progress: bool = True, log=print) -> dict | None:
    """`experiments.train --learner NAME` for a learner other than ddpg (whose trainer,
    `learners.ddpg.trainer.train`, writes its own run directory): train seed cfg.seed into `out` (a finished
    run is reused), then evaluate as DDPG's runs are (`training.final_evaluation`: its final policy,
    PAPER_GROUND and the best fixed switch on the same `train.eval_episodes` starts), its learning
    curve's points on `train.curve_episodes` of those starts; writes config.yaml, eval.json (as
    DDPG's, plus learner, budget and curve) and plots/learning_curve.png. Returns eval.json's
    content, or None when a signal stopped the training."""
    import numpy as np
    import yaml

    from salamander_mjx import config as C
    from salamander_mjx import evaluation, plots, report, rundir, training

    learner = make(name, cfg)
    out = pathlib.Path(out)
    learner.check(cfg.seed, out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(C.to_dict(cfg), sort_keys=False))
    if not learner.train(cfg.seed, out, progress=progress, log=log):
        return None
    points = learner.points(out)
    ev, base, oracle, _ = training.final_evaluation(cfg, learner.final_policy(out))
    n = cfg.train.curve_episodes
    todo = [p for p in points if p.success is None and p.policy is not None]
    evs = evaluation.evaluate(cfg, [p.policy for p in todo], n) if todo else []
    evs = [evs] if isinstance(evs, dict) else evs
    measured = iter(float(np.mean(e["reached"])) for e in evs)
    curve = [
        {"env_steps": p.env_steps, "wall_s": p.wall_s,
         "success": p.success if p.success is not None or p.policy is None else next(measured)}
        for p in points
    ]
    extra = {"learner": name, "settings": learner.settings(), "budget": learner.budget(out), "curve": curve}
    result = training.eval_report(cfg, ev, base, extra=extra, oracle=oracle)
    rundir.save_json(out / "eval.json", result)
    fixed = [report.row("paper_ground", [base]), report.row("best_switch", [oracle])]
    fig = plots.compare_curves({name: [curve]}, {name: learner.label}, fixed, 0.8)
    plots.save({"learning_curve.png": fig}, out / "plots")
    log(
        f"eval: {learner.label} success_rate {result['success_rate']:.2f} +- {result['success_se']:.2f} "
        f"(PAPER_GROUND {result['baseline_success_rate']:.2f}, best fixed switch "
        f"{result['oracle_success_rate']:.2f}) over {cfg.train.eval_episodes} episodes; wrote {out}/eval.json"
    )
    return result


__all__ = ["Learner", "Point", "learner_class", "make", "names", "register", "run_dir", "train_and_evaluate"]
