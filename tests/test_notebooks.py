"""Every notebook in ``notebooks/`` runs top to bottom on tiny data, offline (its files go to a temporary folder)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="notebook execution needs the dev extra (nbclient, nbformat, ipykernel)")
from nbclient import NotebookClient  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, f"no notebooks in {ROOT / 'notebooks'}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_top_to_bottom(path, tmp_path, monkeypatch):
    cells = json.loads(path.read_text())["cells"]
    assert all(cell.get("id") for cell in cells), f"{path.name}: give every cell an id (nbformat.validator.normalize)"
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    # The kernel inherits this environment: the checkout importable, one thread, no Rerun viewer or network sink.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("RERUN", "off")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    work = tmp_path / "notebooks"  # the notebooks write to ../outputs, here tmp_path/outputs
    work.mkdir()
    # A cell that raises fails the test with its traceback (CellExecutionError).
    NotebookClient(notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(work)}}).execute()
