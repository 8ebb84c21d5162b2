"""Every notebook runs top to bottom with its small defaults, and is committed without outputs."""

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

from salamander_mjx import analysis

NB_DIR = pathlib.Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(p.name for p in NB_DIR.glob("*.ipynb"))


def test_the_three_notebooks_exist():
    assert NOTEBOOKS == ["01_cpg.ipynb", "02_mud_friction_sweep.ipynb", "03_training.ipynb"]


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_without_outputs(name):
    nb = nbformat.read(NB_DIR / name, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{name}: clear outputs before committing"
    assert any("parameters" in c.metadata.get("tags", []) for c in nb.cells), f"{name}: no parameter cell"


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """A finished smoke training run, trained once for the notebooks that need a policy."""
    return analysis.train_run(tmp_path_factory.mktemp("nb") / "run", config="smoke")


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(name, smoke_run, monkeypatch):
    monkeypatch.setenv("SALAMANDER_NOTEBOOK_RUN", str(smoke_run))
    monkeypatch.setenv("SALAMANDER_CPU_DEVICES", "1")
    nb = nbformat.read(NB_DIR / name, as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NB_DIR)}}).execute()
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                 if "image/png" in o.get("data", {}))
    assert images >= 3, f"{name}: only {images} figures"
