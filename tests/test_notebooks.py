"""The notebooks run top to bottom on reduced sizes (CORRIDORNAV_FAST=1), with the public API only."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))


def test_notebooks_exist():
    assert {p.name for p in NOTEBOOKS} >= {"region_of_attraction.ipynb", "gain_tuning.ipynb", "paper_reproduction.ipynb"}


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, tmp_path, monkeypatch):
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "store notebooks without outputs"
    monkeypatch.setenv("CORRIDORNAV_FAST", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors


def test_notebooks_use_public_api_only():
    for path in NOTEBOOKS:
        text = path.read_text()
        assert "corridornav." not in text.replace("corridornav.analysis", "").replace("corridornav.design", "") \
            .replace("corridornav.sim", "").replace("corridornav.verification", ""), path
        assert "._" not in "".join(line for line in text.splitlines() if "import" in line), f"private import in {path}"
