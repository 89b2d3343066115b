"""The layers import only downwards: analysis < design < sim < verification < corridornav."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"analysis": 1, "design": 2, "sim": 3, "verification": 4, "corridornav": 5}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
    return found


def _layer_of(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "corridornav":
        return None
    return LAYERS.get(parts[1], 5) if len(parts) > 1 else 5


@pytest.mark.parametrize("folder", list(LAYERS))
def test_no_upward_imports(folder):
    own = LAYERS[folder]
    files = list((ROOT / folder).rglob("*.py"))
    assert files, f"{folder}/ has no python files"
    bad = []
    for f in files:
        for mod in _imports(f):
            layer = _layer_of(mod)
            if layer is not None and layer > own:
                bad.append(f"{f.relative_to(ROOT)} imports {mod}")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_checker_detects_violation(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("from corridornav.sim import world\nimport corridornav.verification.report\n")
    layers = {_layer_of(m) for m in _imports(f)}
    assert layers == {3, 4}
