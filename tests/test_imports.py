"""Lazy imports (issue 12 item 4): python-control, sympy, cvxpy, CasADi and python-flint load only when a command
that needs them runs; ``import corridornav``, ``--help``, ``scenarios`` and ``simulate`` never import them."""

import json
import subprocess
import sys
import tempfile

import pytest

HEAVY = ("control", "sympy", "cvxpy", "casadi", "flint")


def loaded_after(code: str) -> list[str]:
    """The heavy modules in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300,
                       cwd=tempfile.gettempdir())
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_import_corridornav_loads_none_of_the_heavy_libraries():
    assert loaded_after("import corridornav") == []


@pytest.mark.parametrize("argv", [["--help"], ["scenarios"], ["robots"], ["show", "gains", "paper"],
                                  ["simulate", "--duration", "1"]])
def test_light_commands_load_none_of_the_heavy_libraries(argv):
    code = ("import contextlib, io\nfrom corridornav.cli import main\nwith contextlib.redirect_stdout(io.StringIO()):\n"
            f"    try:\n        main({argv!r})\n    except SystemExit:\n        pass")
    assert loaded_after(code) == []


def test_the_heavy_libraries_load_when_needed():
    assert "sympy" in loaded_after("from corridornav.analysis import prove_lyapunov_decrease")
    assert "control" in loaded_after("import corridornav\ncorridornav.closed_loop_nlsys")


def test_every_public_name_resolves():
    import corridornav.analysis as analysis
    import corridornav.design as design
    import corridornav.design.tuning as tuning
    import corridornav.verification as verification

    import corridornav

    for mod in (corridornav, analysis, design, tuning, verification):
        for name in mod.__all__:
            assert getattr(mod, name) is not None, (mod.__name__, name)
        assert set(mod.__all__) <= set(dir(mod))
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        corridornav.nope  # noqa: B018


def test_constants_copied_to_keep_the_cli_light_match_their_source():
    from corridornav.design.tuning.shooting import OBJECTIVES
    from corridornav.sim import logs
    from corridornav.verification.design_job import DEFAULT_CAMPAIGN

    from corridornav import _cli_design, _cli_replay, _cli_tune

    assert _cli_design.DEFAULT_CAMPAIGN == DEFAULT_CAMPAIGN
    assert _cli_tune.OBJECTIVES == OBJECTIVES
    assert (_cli_replay.RANGE_TOPIC, _cli_replay.CLOUD_TOPIC, _cli_replay.ODOM_TOPIC) == (
        logs.RANGE_TOPIC, logs.CLOUD_TOPIC, logs.ODOM_TOPIC)


def test_a_submodule_import_does_not_shadow_the_lazy_name_it_shares():
    code = ("import corridornav.verification.verify\nimport corridornav.analysis.law\n"
            "from corridornav.verification import verify\nfrom corridornav.analysis import law\n"
            "import types\nassert callable(verify) and not isinstance(verify, types.ModuleType), verify\n"
            "assert isinstance(law, types.ModuleType), law")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tempfile.gettempdir())
    assert r.returncode == 0, r.stderr
