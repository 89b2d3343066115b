"""Shared fixtures of the verification tests."""

import contextlib
import io

import pytest

from corridornav.cli import main


@pytest.fixture(scope="session")
def default_design(tmp_path_factory):
    """``corridornav design --campaign 8 --quiet`` (the default robot and task), run once per test process: a full
    design takes minutes, and several tests read what it wrote. Returns ``(out, exit status, terminal output)``; a
    test that changes the directory works on a copy. The tests that use it share the xdist group ``design`` (one
    process runs them all under ``--dist loadgroup``, pyproject's ``addopts``)."""
    out = tmp_path_factory.mktemp("design") / "out dir"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["design", "--out", str(out), "--campaign", "8", "--quiet"])
    return out, rc, buf.getvalue()
