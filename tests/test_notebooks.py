"""The notebooks run top to bottom (jupytext percent scripts executed by nbclient).

Each runs in a fresh IPython kernel from ``notebooks/`` with ``HZDSYNTH_NOTEBOOK_QUICK=1``
(the experiments notebook then walks 8 steps instead of 100); the notebooks' own
``assert`` lines (Pinocchio agreement, orbit exactness, Theorem 1's structure) fail the
cell, and so the test.
"""

from __future__ import annotations

import os
from pathlib import Path

import jupytext
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
#: Seconds a single cell may take (the slowest prepares biped3d's linearization, ~30 s).
CELL_TIMEOUT = 600


@pytest.mark.parametrize("path", sorted(NOTEBOOKS.glob("[0-9][0-9]_*.py")), ids=lambda p: p.stem)
def test_notebook_runs(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HZDSYNTH_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = jupytext.read(path)
    client = NotebookClient(
        notebook, timeout=CELL_TIMEOUT, kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )  # fmt: skip
    client.execute(env=dict(os.environ))
    errors = [
        out for cell in notebook.cells for out in cell.get("outputs", [])
        if out.get("output_type") == "error"
    ]  # fmt: skip
    assert not errors


def test_every_notebook_is_tested_and_linked() -> None:
    names = sorted(p.name for p in NOTEBOOKS.glob("[0-9][0-9]_*.py"))
    assert len(names) == 6
    readme = (NOTEBOOKS.parent / "README.md").read_text()
    for name in names:
        assert f"notebooks/{name}" in readme, name
