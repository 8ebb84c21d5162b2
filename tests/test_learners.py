"""The learner registry: one interface for every learner; a new learner is one class and one
`register` line, and `experiments.train --learner` trains and evaluates it like DDPG's runs."""

import json
import pathlib

import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import cpg, learners, policy, rundir, training
from salamander_mjx.learners import drive_search
from tests.conftest import run_command


class FixedSwitch(learners.Learner):
    """A test learner that learns nothing: Table 1's switch, "found" after one pretend episode."""

    name = "fixed_switch"
    label = "fixed switch (test learner)"

    def train(self, seed, out, progress=False, log=print):
        rundir.save_json(pathlib.Path(out) / "done.json", {"seed": seed})
        return True

    def points(self, out):
        return [learners.Point(10, 1.0, policy.load("paper_switch"), True)]

    def budget(self, out):
        return {"env_steps": 10, "wall_s": 1.0}


def test_builtin_learners_are_registered_in_the_comparison_order():
    assert learners.names()[:5] == ("ddpg", "sac", "ppo", "gradient", "drive_search")
    with pytest.raises(ValueError, match="'nope': not registered; allowed: ddpg, sac"):
        learners.make("nope", sm.load_config("smoke"))
    with pytest.raises(ValueError, match="unknown settings"):
        learners.make("sac", sm.load_config("smoke"), drives=3)


def test_a_new_learner_is_one_class_and_one_register_line(tmp_path, monkeypatch):
    """Registered from outside the package, the test learner is made, trained and evaluated by
    `train_and_evaluate` (what `train --learner` runs): its eval.json holds the same figures as
    the trainer's own final evaluation of its policy, beside PAPER_GROUND and the best switch."""
    monkeypatch.setitem(learners._REGISTRY, "fixed_switch", FixedSwitch)
    assert "fixed_switch" in learners.names()
    cfg = sm.load_config("smoke")
    quiet = lambda *a: None  # noqa: E731
    res = learners.train_and_evaluate("fixed_switch", cfg, tmp_path / "run", progress=False, log=quiet)
    ev, base, oracle, _ = training.final_evaluation(cfg, policy.load("paper_switch"))
    assert res["learner"] == "fixed_switch" and res["budget"] == {"env_steps": 10, "wall_s": 1.0}
    assert res["success_rate"] == ev["success_rate"] and res["baseline_success_rate"] == base["success_rate"]
    np.testing.assert_allclose(res["mean_params_ground"], cpg.PAPER_GROUND, rtol=1e-5, atol=1e-6)
    assert [p["env_steps"] for p in res["curve"]] == [10]
    saved = json.loads((tmp_path / "run" / "eval.json").read_text())
    assert saved["policies"]["policy"]["success_rate"] == res["success_rate"]
    assert (tmp_path / "run" / "plots" / "learning_curve.png").stat().st_size > 10_000


def test_drive_search_spends_the_budget_and_picks_the_best_candidate():
    cfg = sm.load_config("default")  # 60 control steps an episode, 65536 env steps
    k, m, steps = learners.make("drive_search", cfg)._shape()
    assert (k, m, steps) == (16, 68, 60) and k * m * steps <= cfg.train.total_env_steps
    assert learners.make("drive_search", cfg, drives=2000)._shape()[:2] == (1092, 1)  # one episode each
    success = np.array([0.5, 0.9, 0.9, 0.1])
    progress = np.array([3.0, 2.0, 3.5, 4.0])
    assert drive_search._best(success, progress, 4) == 2  # most successes, then the larger progress
    assert drive_search._best(success, progress, 1) == 0
    with pytest.raises(ValueError, match="drives=0"):
        learners.make("drive_search", cfg, drives=0)


@pytest.mark.slow
def test_train_learner_command_runs_the_baseline(tmp_path):
    """`python -m experiments.train --learner drive_search --config smoke`: one batched rollout of
    the candidates, then the run's evaluation; the chosen drive is one of the candidates. Slow (a
    fresh process compiles the candidates' rollout); the default run covers the same path in
    process (test_a_new_learner_is_one_class_and_one_register_line)."""
    out = tmp_path / "ds"
    p = run_command("experiments.train", "--learner", "drive_search", "--config", "smoke", "--out", out,
                    "--no-progress")
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    res = json.loads((out / "eval.json").read_text())
    found = json.loads((out / "result.json").read_text())
    assert res["learner"] == "drive_search" and len(found["drives"]) == 9  # 96 env steps / 10 per episode
    mud_drive = res["mean_params_mud"][cpg.PARAM_NAMES.index("drive")]
    if mud_drive is not None:  # the smoke episodes (0.2 s) may never reach the mud
        assert min(abs(mud_drive - d) for d in found["drives"]) < 1e-4
    bad = run_command("experiments.train", "--learner", "nope", "--config", "smoke", "--out", tmp_path / "x")
    assert bad.returncode == 2 and "'nope': not registered" in bad.stderr
