"""experiments.mud_gait_search end to end on a tiny budget: JSON and PNG written, rates in [0, 1]."""

import json
import os
import subprocess
import sys

import pytest

from salamander_mjx import cpg

from tests.test_train_cli import ROOT

TINY = ["sim.ctrl_dt=0.02", "task.episode_length_s=0.2"]


def _search(*args):
    """Run the CLI with `args` on one CPU device; the completed process."""
    return subprocess.run(
        [sys.executable, "-m", "experiments.mud_gait_search", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
        env={**os.environ, "SALAMANDER_CPU_DEVICES": "1"},
    )


@pytest.mark.slow
def test_tiny_search_writes_results(tmp_path):
    """Slow (two search stages, each its own evaluation programs); the default run covers the same
    command, its evaluation of gaits on the course and its JSON and PNG output with
    test_drives_mode_reports_every_outcome_and_refuses_bad_drives."""
    p = _search("--candidates", "4", "--top", "2", "--repeats", "2", "--out", str(tmp_path), *TINY)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads((tmp_path / "mud_gait_search.json").read_text())
    assert len(res["top"]) == 2 and res["stage1_candidates"] == 4
    for r in [
        res["paper_ground_success"],
        res["paper_switch_success"],
        *(t["success_rate"] for t in res["top"]),
    ]:
        assert 0.0 <= r <= 1.0
    assert len(res["top"][0]["mud_params"]) == 26
    assert (tmp_path / "mud_gait_search.png").stat().st_size > 1000


@pytest.mark.slow  # a second search run; default run: tiny search
def test_centre_drive_moves_the_search_and_is_checked(tmp_path, cli):
    p = _search(
        "--centre-drive",
        "3.6",
        "--spread",
        "0.01",
        "--candidates",
        "2",
        "--top",
        "1",
        "--repeats",
        "1",
        "--out",
        str(tmp_path),
        *TINY,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads((tmp_path / "mud_gait_search.json").read_text())
    assert res["centre_drive"] == 3.6 and 0.0 <= res["centre_success"] <= 1.0
    params = dict(zip(cpg.PARAM_NAMES, res["top"][0]["mud_params"]))
    assert abs(params["drive"] - 3.6) < 0.05  # spread 0.01 normalized around drive 3.6, not 3.01
    assert abs(params["rho"] - cpg.PAPER_GROUND[cpg.PARAM_NAMES.index("rho")]) < 1.0
    bad = cli("experiments.mud_gait_search", "--centre-drive", "99")
    assert bad.returncode == 2 and "--centre-drive=99" in bad.stderr and "allowed" in bad.stderr


@pytest.mark.slow  # 52 directions; default run: tiny search, drives mode
def test_sensitivity_mode_writes_52_directions(tmp_path):
    p = _search("--sensitivity", "0.3", "--repeats", "1", "--out", str(tmp_path), *TINY)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads((tmp_path / "mud_sensitivity.json").read_text())
    assert len(res["params"]) == 26 and set(res["params"]["drive"]) == {"minus", "plus"}
    assert (tmp_path / "mud_sensitivity.png").stat().st_size > 1000


def test_drives_mode_reports_every_outcome_and_refuses_bad_drives(tmp_path, cli):
    p = _search("--drives", "3.3,3.6", "--repeats", "2", "--out", str(tmp_path), *TINY)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads((tmp_path / "mud_drives.json").read_text())
    assert [g["mud_drive"] for g in res["gaits"]] == [None, None, 3.3, 3.6]  # + the Table 1 switch
    assert [g["gait"] for g in res["gaits"]][:2] == ["PAPER_GROUND", "PAPER_GROUND->PAPER_MUD"]
    for g in res["gaits"]:
        assert sum(g["outcome"].values()) == pytest.approx(1.0) and 0.0 <= g["flipped_rate"] <= 1.0
    assert (tmp_path / "mud_drives.png").stat().st_size > 1000
    bad = cli("experiments.mud_gait_search", "--drives", "3.3,99")
    assert bad.returncode == 2 and "--drives='3.3,99'" in bad.stderr and "allowed" in bad.stderr
