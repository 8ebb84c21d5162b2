"""Every notebook runs top to bottom with its small defaults, and is committed without outputs."""

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

NB_DIR = pathlib.Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(p.name for p in NB_DIR.glob("*.ipynb"))


def test_the_three_notebooks_exist():
    assert NOTEBOOKS == ["01_cpg.ipynb", "02_mud_friction_sweep.ipynb", "03_training.ipynb"]


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_without_outputs(name):
    nb = nbformat.read(NB_DIR / name, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, (
                f"{name}: clear outputs before committing"
            )
    assert any("parameters" in c.metadata.get("tags", []) for c in nb.cells), f"{name}: no parameter cell"


def _execute(path: pathlib.Path, parameters: dict | None = None) -> int:
    """Run a notebook top to bottom with its own folder as working directory (Jupyter's Run All);
    returns the number of figures it drew. `parameters` are injected as a cell after the one tagged
    "parameters" (papermill's convention), as a user would edit that cell."""
    nb = nbformat.read(path, as_version=4)
    if parameters:
        i = next(k for k, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", []))
        src = "\n".join(f"{k} = {v!r}" for k, v in parameters.items())
        nb.cells.insert(i + 1, nbformat.v4.new_code_cell(src, metadata={"tags": ["injected-parameters"]}))
    NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    return sum(
        1
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if "image/png" in o.get("data", {})
    )


def test_cpg_notebook_executes(monkeypatch):
    monkeypatch.setenv("SALAMANDER_CPU_DEVICES", "1")
    assert _execute(NB_DIR / "01_cpg.ipynb") >= 3


def test_policy_notebooks_run_on_the_suite_s_programs(smoke_run, monkeypatch):
    """02 and 03 with their parameter cells set to the test suite's small physics (tests/conftest.py
    SMALL, test_sweep's duration, a chunk of 4 envs) and the session's smoke run as RUN_DIR: every
    library call of both notebooks runs (sweeps of fixed gaits, the heat map, a trained policy's
    sweep, its curves, parameters, joint traces and snapshots) on programs test_sweep compiles too."""
    from tests.conftest import SMALL
    from tests.test_sweep import DUR

    monkeypatch.setenv("SALAMANDER_CPU_DEVICES", "1")
    small = {"OVERRIDES": [*SMALL, "terrain.mud_start=-1"], "DURATION_S": DUR, "CHUNK": 4}
    nb02 = {"N_FRICTION": 4, "N_DAMPING": 2, **small, "RUN_DIR": str(smoke_run)}
    assert _execute(NB_DIR / "02_mud_friction_sweep.ipynb", nb02) >= 3
    assert _execute(NB_DIR / "03_training.ipynb", {"RUN_DIR": str(smoke_run), "TRACE_S": 0.1}) >= 3


@pytest.mark.slow
def test_policy_notebooks_run_as_a_new_user_runs_them(tmp_path, monkeypatch):
    """Slow (trains the smoke policy in a kernel, sweeps at the notebooks' own defaults); the default
    run covers the same cells with test_policy_notebooks_run_on_the_suite_s_programs.

    02 and 03 opened from notebooks/ with Run All and no SALAMANDER_NOTEBOOK_RUN: the first
    trains the smoke policy into the repository's runs/notebook_smoke (here a copy of the layout:
    <tmp>/notebooks/*.ipynb, <tmp>/runs/), the second finds and uses it."""
    import shutil

    monkeypatch.delenv("SALAMANDER_NOTEBOOK_RUN", raising=False)
    monkeypatch.setenv("SALAMANDER_CPU_DEVICES", "1")
    nb_dir = tmp_path / "notebooks"
    nb_dir.mkdir()
    for name in ("02_mud_friction_sweep.ipynb", "03_training.ipynb"):
        shutil.copy(NB_DIR / name, nb_dir / name)
    assert _execute(nb_dir / "02_mud_friction_sweep.ipynb") >= 3
    run = tmp_path / "runs" / "notebook_smoke"
    assert (run / "eval.json").is_file() and (run / "checkpoints" / "LATEST").is_file()
    stamp = (run / "eval.json").stat().st_mtime
    assert _execute(nb_dir / "03_training.ipynb") >= 3
    assert (run / "eval.json").stat().st_mtime == stamp  # reused, not trained again
