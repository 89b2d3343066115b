import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from corridornav.cli import main


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "corridornav", *args], capture_output=True, text=True, timeout=900,
                          cwd=cwd or tempfile.gettempdir())


@pytest.mark.slow
@pytest.mark.xdist_group("design")
def test_design_default_writes_everything(default_design, tmp_path):
    out, rc, term = default_design
    names = {p.name for p in out.iterdir()}
    assert {"gains.toml", "report.html", "report.md", "report.json", "runs"} <= names
    data = json.loads((out / "report.json").read_text())
    claims = {c["id"]: c for c in data["claims"]}
    # 8 runs can never show a 1 % bound (299 needed): deployed_safety fails, and with it the exit status,
    # even when every analytic claim holds
    assert not claims["deployed_safety"]["holds"] and claims["deployed_safety"]["method"] == "statistical"
    assert claims["deployed_safety"]["evidence"]["runs"] == 8
    assert rc == 1 and not data["all_hold"]
    # the design was chosen among the tuner's candidates by the campaign, and the report says so
    assert data["selection"]["chosen"] == data["gains"]["name"] and data["selection"]["candidates"]
    assert data["verdict"]["verdict"] == ("undecided" if claims["deployed_safety"]["evidence"]["failures"] == 0 else "fail")
    assert data["verdict"]["numbers"][0][0].startswith("Deployed safety")
    ids = [s["id"] for s in data["sections"]]
    for sid in ("summary", "robot", "verdicts", "proof", "region", "linear", "simulation", "scenarios", "campaign",
                "comparison", "reproduction"):
        assert sid in ids
    assert data["simulation"]["campaign"]["n_runs"] == 8
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 5
    assert html.index("Deployed safety") < html.index("Analytic claims") < html.index("1. Robot")
    md = (out / "report.md").read_text()
    assert "(report_figures/phase_plane.png)" in md and (out / "report_figures" / "phase_plane.png").exists()
    assert not any(p.name.startswith(".corridornav-design-") for p in out.iterdir())  # staging removed
    camp = json.loads((out / "runs" / "campaign.json").read_text())
    assert set(camp) == {data["gains"]["name"], "paper"} and len(camp["paper"]["runs"]) == 8
    assert term.index("Verdict at a glance") < term.index("Deployed safety") < term.index("Analytic claims")
    assert term.index("Analytic claims") < term.index("settling")
    # the written gains verify with the CLI
    r = run("verify", "--gains", str(out / "gains.toml"), "--json", str(tmp_path / "v.json"))
    assert r.returncode in (0, 1), r.stderr
    assert json.loads((tmp_path / "v.json").read_text())["gains"]["name"] == data["gains"]["name"]


def _without_times(x):
    """A report.json / campaign.json without what depends on the clock (durations, the command line)."""
    if isinstance(x, dict):
        return {k: _without_times(v) for k, v in x.items()
                if k not in ("seconds", "build_seconds", "timing", "command") and not k.endswith("_seconds")}
    if isinstance(x, list):
        return [_without_times(v) for v in x]
    return x


@pytest.mark.slow
@pytest.mark.xdist_group("design")
def test_design_on_worker_processes_equals_in_process(default_design, tmp_path):
    """With --workers 2 the paper's campaign, verification and scenarios run on the pool while the candidates are
    tuned, and the designed gains' scenarios on the pool after: every result equals the in-process run (the default
    with 8 runs, the shared design)."""
    outs = {"1": default_design[0], "2": tmp_path / "w2"}
    assert main(["design", "--out", str(outs["2"]), "--campaign", "8", "--quiet", "--workers", "2"]) == 1
    data = {w: json.loads((o / "report.json").read_text()) for w, o in outs.items()}
    assert "campaign of the paper's gains (background)" in data["2"]["timing"]
    assert "campaign of the paper's gains (background)" not in data["1"]["timing"]
    a, b = _without_times(data["1"]), _without_times(data["2"])
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == b[key], key
    for f in sorted(p.name for p in (outs["1"] / "runs").glob("*.json")):
        assert _without_times(json.loads((outs["1"] / "runs" / f).read_text())) == \
            _without_times(json.loads((outs["2"] / "runs" / f).read_text())), f


@pytest.mark.slow
def test_verify_campaign_adds_deployed_safety(tmp_path):
    r = run("verify", "--campaign", "3", "--json", str(tmp_path / "v.json"))
    assert r.returncode == 1, r.stderr  # 3 runs cannot show 1 % (and the paper's gains fail an analytic claim)
    data = json.loads((tmp_path / "v.json").read_text())
    c = next(c for c in data["claims"] if c["id"] == "deployed_safety")
    assert c["evidence"]["runs"] == 3 and c["evidence"]["upper_bound"] > 0.01 and not c["holds"]


def test_verify_bad_campaign_exit_2():
    r = run("verify", "--campaign", "-3")
    assert r.returncode == 2
    assert "verify --campaign: expected an integer of at least 0 and at most 5000, got '-3'" in r.stderr
    assert "Traceback" not in r.stderr


def test_design_unknown_robot_exit_2(tmp_path):
    r = run("design", "--robot", "no-such-robot", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "robot: expected a built-in name" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_design_unwritable_dir_exit_2():
    # /proc refuses new directories even to root
    r = run("design", "--out", "/proc/corridornav-test/out")
    assert r.returncode == 2 and "expected a writable directory" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_design_out_is_a_file_exit_2(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    r = run("design", "--out", str(f))
    assert r.returncode == 2 and "expected a directory, got the file" in r.stderr
    assert f.read_text() == "x"


@pytest.mark.slow
def test_design_infeasible_exit_1_no_files(tmp_path):
    text = Path(run("show", "robot", "pioneer-2dx").stdout)
    robot = tmp_path / "slow.toml"
    body = str(text).replace("omega_max = 1.0471975511965976", "omega_max = 0.05")
    robot.write_text(body)
    out = tmp_path / "o"
    r = run("design", "--robot", str(robot), "--out", str(out), "--campaign", "0")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "infeasible" in r.stderr and "omega_max" in r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_design_robot_without_side_pairs_fails_early(tmp_path):
    r = run("design", "--robot", "amigobot", "--out", str(tmp_path / "o"), "--quiet")
    # a limit of the robot, not bad input: exit 1 with the limiting constraint named, before any work
    assert r.returncode == 1 and "side-looking pair" in r.stderr and "Traceback" not in r.stderr
    assert "infeasible" in r.stderr and "side_sonar_pair" in r.stderr
    assert not (tmp_path / "o").exists()
