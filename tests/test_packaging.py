"""The wheel contains the four layers under corridornav.*, their data files and py.typed, nothing generic."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_contents(tmp_path):
    r = subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(tmp_path), str(ROOT)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = tmp_path.glob("corridornav-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"corridornav", next(t for t in tops if t.endswith(".dist-info"))}
    for pkg in ("analysis", "design", "sim", "verification"):
        assert f"corridornav/{pkg}/__init__.py" in names
    assert "corridornav/py.typed" in names
    assert "corridornav/analysis/data/gains/paper.toml" in names
    assert "corridornav/design/data/robots/pioneer-2dx.toml" in names
    assert not any(n.startswith("corridornav/tests") for n in names)
    entry = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "corridornav = corridornav.cli:main" in entry
