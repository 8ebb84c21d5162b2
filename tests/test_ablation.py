"""The ablation of the defaults against the paper (salamander_mjx/ablation.py, experiments/ablate.py):
every row is a valid config that differs from the default exactly in its fields, whose values are
configs/paper.yaml's; the table reads runs as they are; bad rows are refused in one line."""

import json

import numpy as np
import pytest

from salamander_mjx import ablation
from salamander_mjx import config as C


def _flat(cfg) -> dict:
    data = C.to_dict(cfg)
    return {f"{s}.{k}": v for s, sec in data.items() if isinstance(sec, dict) for k, v in sec.items()}


@pytest.mark.parametrize("name", list(ablation.FIELDS))
def test_each_row_is_the_default_with_the_papers_values_of_its_fields(name):
    default, paper = _flat(C.load_config("default")), _flat(C.load_config("paper"))
    row = _flat(ablation.config_for(name))
    changed = {k for k in row if row[k] != default[k]}
    field = ablation.FIELDS[name]
    assert all(row[k] == paper[k] for k in field.keys)
    assert set(field.keys) <= changed  # each key really differs from the default
    budget = {"train.total_env_steps", "train.steps_per_chunk", "ddpg.warmup_steps", "ddpg.updates_per_step"}
    assert changed - set(field.keys) == (budget if field.rescale else set())


def test_the_control_step_row_keeps_the_defaults_simulated_time_and_updates():
    d, c = C.load_config("default"), ablation.config_for("control_step")
    k = round(d.sim.ctrl_dt / c.sim.ctrl_dt)
    assert k == 10 and c.n_substeps * k == d.n_substeps
    assert c.train.total_env_steps * c.sim.ctrl_dt == pytest.approx(d.train.total_env_steps * d.sim.ctrl_dt)
    assert c.train.steps_per_chunk * c.sim.ctrl_dt == pytest.approx(d.train.steps_per_chunk * d.sim.ctrl_dt)
    assert c.ddpg.warmup_steps * c.sim.ctrl_dt == pytest.approx(d.ddpg.warmup_steps * d.sim.ctrl_dt)
    updates = lambda cfg: cfg.ddpg.updates_per_step * cfg.train.total_env_steps / cfg.train.num_envs  # noqa: E731
    assert abs(updates(c) / updates(d) - 1) < 0.02


def test_unknown_row_is_refused_naming_the_allowed_ones():
    with pytest.raises(C.ConfigError, match="'speed': unknown; expected one of default, reward"):
        ablation.overrides("speed")


def _eval(success, drive_mud, flagged=None):
    names = ["drive", "other"]
    return {
        "success_rate": success, "success_se": (success * (1 - success) / 128) ** 0.5, "eval_episodes": 128,
        "baseline_success_rate": 0.0, "pretrained_success_rate": 0.0, "param_names": names,
        "mean_params_mud": [drive_mud, 1.0], "mean_params_ground": [3.2, 1.0], "flipped_rate": 0.0,
        "critic_diverging_chunks": flagged, "wall_time_s": 600.0,
    }


def test_a_row_reports_spread_collapse_and_critic_flags_from_its_runs():
    curve = [{"curve_success_rate": float("nan")}, {"curve_success_rate": 1.0}]
    runs = {
        0: ablation.run_figures(_eval(0.5, 2.0), curve),  # 0.5 < best 1.0 - 0.1: collapsed
        1: ablation.run_figures(_eval(0.95, 2.2, flagged=[7, 8]), curve),
        2: ablation.run_figures(_eval(1.0, 2.4), []),
    }
    r = ablation.row("gamma", runs)
    assert r["success_min"] == 0.5 and r["success_max"] == 1.0
    assert r["success_mean"] == pytest.approx((0.5 + 0.95 + 1.0) / 3)
    assert r["collapsed_seeds"] == 1 and r["flagged_seeds"] == 1
    assert r["drive_mud_mean"] == pytest.approx(2.2)
    ref = ablation.row("default", {0: ablation.run_figures(_eval(1.0, 2.0), [])})
    text = ablation.markdown([ref, r], 3, "abc1234", "python -m experiments.ablate", ["tau (seed 0)"])
    line = next(x for x in text.splitlines() if x.startswith("| gamma"))
    assert "gamma 0.9" in line and "gamma 0.99" in line and "-0.18" in line and "1/3" in line
    assert "| default (1 of 3 seeds)" in text
    assert "Not finished when this page was written: tau (seed 0)" in text
    assert "sim.backend=c, 1024 envs x 64" in " ".join(text.split())  # the default's header
    old = C.load_config("default", ["sim.backend=mjx", "train.num_envs=512", "train.total_env_steps=32768"])
    text = ablation.markdown([ref, r], 3, "abc1234", "python -m experiments.ablate", [], old)
    assert "sim.backend=mjx, 512 envs x 64" in " ".join(text.split())  # the runs' own config


def test_report_only_reads_runs_and_writes_the_table(tmp_path):
    from experiments import ablate
    from salamander_mjx.rundir import RunDir

    run = RunDir(tmp_path / "runs" / "default" / "seed-0")
    run.create(C.to_dict(ablation.config_for("default")))
    run.save_eval(_eval(0.9, 2.0))
    run.append_metrics({"chunk": 1, "curve_success_rate": 0.9})
    doc = tmp_path / "ablation.md"
    rc = ablate.main(["--out", str(tmp_path / "runs"), "--doc", str(doc), "--seeds", "0", "--report-only"])
    assert rc == 0
    assert "| default | | | 0: 0.90 (0.03) |" in doc.read_text().replace("|  |  |", "| | |")
    data = json.loads((tmp_path / "ablation.json").read_text())  # the book, beside the table
    assert data["rows"][0]["success_mean"] == 0.9 and data["rows"][1]["seeds"] == []
    rec = data["runs"]["default/seed-0"]
    assert rec["figures"]["success"] == 0.9 and rec["config"]["seed"] == 0 and rec["commit"] == "unknown"
    assert (tmp_path / "ablation.png").stat().st_size > 0 and "](ablation.png)" in doc.read_text()


def _record(name, seed, success, **config_overrides):
    figures = ablation.run_figures(_eval(success, 2.0), [{"curve_success_rate": success}])
    cfg = ablation.config_for(name, [f"{k}={v}" for k, v in config_overrides.items()], seed)
    return {"figures": figures, "config": C.core_dict(cfg), "commit": "abc1234",
            "source": "run directory elsewhere"}


def test_a_recorded_run_without_its_directory_stays_in_the_table_and_is_not_trained(tmp_path, capsys):
    """The book beside the table keeps what the run directories held: a new checkout (no runs/)
    rewrites the same table and does not train the recorded runs again; a run directory supersedes
    its record; a record made with another config is refused, not read."""
    from experiments import ablate
    from salamander_mjx.rundir import RunDir

    doc, out = tmp_path / "ablation.md", tmp_path / "runs"
    book = {"runs": {"default/seed-0": _record("default", 0, 0.75),
                     "gamma/seed-0": _record("gamma", 0, 0.25)}}
    (tmp_path / "ablation.json").write_text(json.dumps(book))
    args = ["--out", str(out), "--doc", str(doc), "--seeds", "0", "--rows", "default,gamma"]
    assert ablate.main([*args, "--report-only"]) == 0
    text = doc.read_text()
    assert "0: 0.75 (0.04)" in text and "0: 0.25 (0.04)" in text and "-0.50" in text
    assert "Not finished" not in text
    # training the same rows: every run is recorded, so nothing is trained and nothing is made
    assert ablate.main([*args, "--no-progress"]) == 0
    said = capsys.readouterr().out
    assert "default seed 0: recorded in" in said and "(commit abc1234), reused" in said
    assert not out.exists()
    # a run directory supersedes its record (and is recorded in its place)
    run = RunDir(out / "gamma" / "seed-0")
    run.create(C.to_dict(ablation.config_for("gamma", (), 0)))
    run.save_eval(_eval(0.5, 2.0))
    assert ablate.main([*args, "--report-only"]) == 0
    assert "0: 0.50 (0.04)" in doc.read_text()
    data = json.loads((tmp_path / "ablation.json").read_text())
    assert data["runs"]["gamma/seed-0"]["figures"]["success"] == 0.5
    assert data["runs"]["gamma/seed-0"]["commit"] == "abc1234"  # the record's commit is kept
    # another config: left out of the table (said under it), and refused by a training command
    book = json.loads((tmp_path / "ablation.json").read_text())
    book["runs"]["default/seed-0"] = _record("default", 0, 0.75, **{"ddpg.tau": 0.01})
    (tmp_path / "ablation.json").write_text(json.dumps(book))
    assert ablate.main([*args, "--report-only"]) == 0
    text = doc.read_text()
    assert "default (seed 0)" in text and "with another config than this command's" in text
    assert ablate.main([*args, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "default seed 0 is recorded in" in err and "ddpg.tau: 0.01 in the record, 0.005 asked for" in err


def test_a_row_known_only_by_success_takes_its_recorded_row_figures():
    """Runs known by their success alone (figures None) count in the success columns; the row's
    drives and counts come from its record over exactly those seeds, else they are unknown ("-")."""
    bare = {k: None for k in ablation.run_figures(_eval(1.0, 2.0), [])}
    runs = {s: {**bare, "success": v, "se": 0.0, "episodes": 128} for s, v in ((0, 1.0), (1, 0.5))}
    r = ablation.row("noise", runs)
    assert r["success_mean"] == 0.75 and r["collapsed_seeds"] is None and np.isnan(r["drive_mud_mean"])
    text = ablation.markdown([r], 2, "abc", "cmd", [])
    line = next(x for x in text.splitlines() if x.startswith("| noise"))
    assert line.endswith("| - (-) | -/2 | -/2 |")
    rec = {"seeds": [0, 1], "source": "a table", "drive_mud_mean": 3.6, "drive_ground_mean": 3.2,
           "paper_ground_mean": 0.0, "pretrained_mean": 0.0, "collapsed_seeds": 1, "flagged_seeds": 0}
    r = ablation.row("noise", runs, rec)
    assert r["drive_mud_mean"] == 3.6 and r["collapsed_seeds"] == 1 and r["recorded"] == "a table"
    assert ablation.row("noise", {0: runs[0]}, rec)["collapsed_seeds"] is None  # other seeds: not used


def test_bad_rows_or_seeds_get_one_error_line(capsys):
    from experiments import ablate

    assert ablate.main(["--rows", "default,speed", "--report-only"]) == 2
    err = capsys.readouterr().err
    assert "--rows: 'speed' is not a row; allowed: default, reward" in err
    assert len(err.strip().splitlines()) == 1
    assert ablate.main(["--seeds", "0,0", "--report-only"]) == 2
    assert "expected distinct items" in capsys.readouterr().err


def test_commits_of_runs_in_an_older_book_are_kept_until_their_rows_are_reported(tmp_path):
    """An ablation.json of the older layout (a "commits" map beside the runs) names the commit of
    each run; a table of some rows keeps the map, and a later table of the other rows uses it."""
    from experiments import ablate
    from salamander_mjx.rundir import RunDir

    out, doc = tmp_path / "runs", tmp_path / "ablation.md"
    run = RunDir(out / "gamma" / "seed-0")
    run.create(C.to_dict(ablation.config_for("gamma", (), 0)))
    run.save_eval(_eval(0.5, 2.0))
    (out / "ablation.json").write_text(json.dumps({"commits": {"gamma/seed-0": "def5678"}}))
    base = ["--out", str(out), "--seeds", "0", "--report-only"]
    assert ablate.main([*base, "--doc", str(out / "ablation.md"), "--rows", "default"]) == 0
    assert json.loads((out / "ablation.json").read_text())["commits"] == {"gamma/seed-0": "def5678"}
    assert ablate.main([*base, "--doc", str(doc), "--rows", "gamma"]) == 0
    assert json.loads((tmp_path / "ablation.json").read_text())["runs"]["gamma/seed-0"]["commit"] == "def5678"
