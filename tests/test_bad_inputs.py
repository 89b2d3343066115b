"""Extreme and malformed inputs: each is a one-line error naming the field or flag (exit 2), or an honest claim
failure (exit 1), never a traceback, a hang or an unbounded allocation.

Every case runs ``corridornav`` in a subprocess with a timeout (a hang fails the test) and an address-space
limit (an allocation of tens of GiB fails it), outside the checkout so the installed package is used.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

TIMEOUT = 60  # s; generous for a loaded 2-core machine, far below the hours of the old behaviour
MEMORY = 3 * 1024**3  # bytes of address space per case


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))


def run(*args: str, cwd: str | Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "corridornav", *args], capture_output=True, text=True, timeout=TIMEOUT,
                          cwd=str(cwd or tempfile.gettempdir()), preexec_fn=_limit)


PAPER = """name = "edited"
[law]
k1 = 0.8
k2 = 0.8
a1 = 2.0
a2 = 2.0
k = 0.3
u_d = 0.3
[avoidance]
k_psi = 1.0
gamma = 0.1
B = 0.5
K = 1.0
a = 0.5
d_min = 0.15
d_max = 1.0
"""

SCENARIO = """name = "bad"
duration = 10.0
reference = [[0.0, 0.0], [10.0, 0.0]]
[start]
x = 0.5
y = 0.0
"""
CORRIDOR_WALLS = "walls = [[0.0, 0.7, 10.0, 0.7], [0.0, -0.7, 10.0, -0.7]]\n"


def gains_file(tmp: Path, **law: str) -> str:
    text = PAPER
    for key, value in law.items():
        text = text.replace(f"\n{key} = ", f"\n{key} = {value}  # was ", 1)
    p = tmp / "g.toml"
    p.write_text(text)
    return str(p)


def scenario_file(tmp: Path, body: str) -> str:
    p = tmp / "s.toml"
    p.write_text(SCENARIO.replace("[start]", body + "[start]"))
    return str(p)


def robot_file(tmp: Path, line: str) -> str:
    """The built-in Pioneer 2-DX profile with the line ``key = ...`` replaced by ``line``."""
    from importlib.resources import files

    text = files("corridornav.design").joinpath("data/robots/pioneer-2dx.toml").read_text()
    key = line.split("=")[0].strip()
    out = [line if ln.split("=")[0].strip() == key and not ln.startswith("#") else ln for ln in text.splitlines()]
    p = tmp / "r.toml"
    p.write_text("\n".join(out) + "\n")
    return str(p)


def _big(tmp: Path) -> str:
    p = tmp / "big.toml"
    p.write_text("# padding\n" * 200_000)
    return str(p)


def _foreign(tmp: Path) -> str:
    d = tmp / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("my notes")
    return str(d)


def _a_file(tmp: Path) -> str:
    p = tmp / "plain.txt"
    p.write_text("x")
    return str(p)


# (id, argv builder (tmp -> argv), exit status, text that must be in stderr (exit 2) or stdout (exit 1))
CASES = [
    ("k1-1e300", lambda t: ["verify", "--gains", gains_file(t, k1="1e300")], 2, "gains.law.k1: expected at most 1e+09 rad/s"),
    ("k1-1e-300", lambda t: ["verify", "--gains", gains_file(t, k1="1e-300")], 2, "gains.law.k1: expected 0 or at least 1e-09"),
    ("ud-1e300", lambda t: ["verify", "--gains", gains_file(t, u_d="1e300")], 2, "gains.law.u_d: expected at most 343 m/s"),
    ("ud-1e300-simulate", lambda t: ["simulate", "--gains", gains_file(t, u_d="1e300")], 2, "gains.law.u_d: expected at most"),
    ("duration-1e9", lambda t: ["simulate", "--duration", "1e9"], 2, "simulate --duration: expected a run that fits"),
    ("campaign-100000", lambda t: ["design", "--campaign", "100000", "--out", str(t / "o")], 2,
     "design --campaign: expected an integer of at least 0 and at most 5000, got '100000'"),
    ("campaign-negative", lambda t: ["design", "--campaign", "-1", "--out", str(t / "o")], 2,
     "design --campaign: expected an integer of at least 0"),
    ("gains-dev-zero", lambda t: ["verify", "--gains", "/dev/zero"], 2, "gains: expected a regular TOML file"),
    ("gains-huge-file", lambda t: ["verify", "--gains", _big(t)], 2, "gains: expected a TOML file of at most 1048576 bytes"),
    ("robot-dev-zero", lambda t: ["simulate", "--robot", "/dev/zero"], 2, "robot: expected a regular TOML file"),
    ("out-empty", lambda t: ["design", "--out", ""], 2, "design --out: expected a directory path, got ''"),
    ("out-foreign", lambda t: ["design", "--out", _foreign(t)], 2, "was not written by corridornav"),
    ("out-is-a-file", lambda t: ["design", "--out", _a_file(t)], 2, "design --out: expected a directory, got the file"),
    ("verify-json-no-dir", lambda t: ["verify", "--json", str(t / "no" / "x.json")], 2,
     "verify --json: expected a path in an existing directory"),
    ("verify-json-is-dir", lambda t: ["verify", "--json", str(t)], 2, "verify --json: expected a file path, got the directory"),
    ("verify-html-suffix", lambda t: ["verify", "--html", str(t / "r.txt")], 2,
     "verify --html: expected a file name ending in .html"),
    ("verify-md-no-dir", lambda t: ["verify", "--md", str(t / "no" / "r.md")], 2, "verify --md: expected a path in an existing"),
    ("simulate-plot-txt", lambda t: ["simulate", "--plot", str(t / "x.txt")], 2,
     "simulate --plot: expected a file name ending in .png, .pdf, .svg"),
    ("simulate-gif-png", lambda t: ["simulate", "--gif", str(t / "x.png")], 2,
     "simulate --gif: expected a file name ending in .gif"),
    ("simulate-json-no-dir", lambda t: ["simulate", "--json", str(t / "no" / "x.json")], 2, "simulate --json: expected a path"),
    ("simulate-save-no-dir", lambda t: ["simulate", "--save", str(t / "no" / "run")], 2, "simulate --save: expected a path"),
    ("tune-out-no-dir", lambda t: ["tune", "--out", str(t / "no" / "g.toml")], 2, "tune --out: expected a path in an existing"),
    ("tune-json-is-dir", lambda t: ["tune", "--json", str(t)], 2, "tune --json: expected a file path, got the directory"),
    ("robot-dt-1e6", lambda t: ["simulate", "--robot", robot_file(t, "dt = 1e6")], 2,
     "RobotProfile.dt: expected a control period in [0.001, 10] s, got 1000000.0"),
    ("robot-dt-1e-300", lambda t: ["verify", "--robot", robot_file(t, "dt = 1e-300")], 2,
     "RobotProfile.dt: expected a control period in [0.001, 10] s"),
    ("verify-seed-negative", lambda t: ["verify", "--seed", "-1"], 2, "verify --seed: expected an integer of at least 0"),
    ("simulate-seed-negative", lambda t: ["simulate", "--seed", "-1"], 2, "simulate --seed: expected an integer of at least 0"),
    ("design-seed-text", lambda t: ["design", "--seed", "x"], 2, "design --seed: expected an integer of at least 0"),
    ("wall-chain-crossing", lambda t: ["simulate", "--scenario", scenario_file(
        t, CORRIDOR_WALLS + "wall_chains = [[[2.0, 0.5], [4.0, -0.5], [4.0, 0.5], [2.0, -0.5]]]\n")], 2,
     "scenario.wall_chains[0]: expected a chain that does not cross itself, got pieces 0 and 2 crossing"),
    ("polygon-bow-tie", lambda t: ["simulate", "--scenario", scenario_file(
        t, CORRIDOR_WALLS + "[[obstacle]]\nshape = \"polygon\"\npoints = [[5.0, 0.2], [6.0, -0.2], [6.0, 0.2], [5.0, -0.2]]\n")],
     2, "scenario.obstacle[0].points: expected a polygon that does not cross itself"),
    ("goal-outside-map", lambda t: ["simulate", "--scenario", scenario_file(
        t, CORRIDOR_WALLS + "[goal]\nx = 50.0\ny = 0.0\n")], 2, "scenario.goal: expected a point inside the map"),
    ("amigobot-simulate", lambda t: ["simulate", "--robot", "amigobot"], 2,
     "simulate --robot: RobotProfile.sonar: expected a side-looking pair"),
    # design --robot amigobot is not bad input but a limit of the robot: exit 1 naming side_sonar_pair, before any
    # work (tests/verification/test_design_job.py::test_design_robot_without_side_pairs_fails_early)
]


@pytest.mark.parametrize("build, status, text", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_naming_the_field(build, status, text, tmp_path):
    r = run(*build(tmp_path), cwd=tmp_path)
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert r.returncode == status, (r.returncode, r.stderr[-500:])
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("corridornav: error:")]
    assert len(lines) == 1 and text in lines[0], r.stderr
    assert not (tmp_path / "o").exists()  # a refused design leaves no output directory behind


@pytest.mark.slow
@pytest.mark.parametrize("k1", ["1e6", "1e9"])
def test_huge_but_finite_gain_fails_its_claims_honestly(k1, tmp_path):
    r = run("verify", "--gains", gains_file(tmp_path, k1=k1), cwd=tmp_path)
    assert "Traceback" not in r.stderr
    assert r.returncode == 1 and "FAILS turn_rate_limit" in r.stdout and "some claims FAIL" in r.stdout


def test_u_d_above_the_wheel_limit_warns(tmp_path):
    r = run("simulate", "--gains", gains_file(tmp_path, u_d="0.6"), "--duration", "1", cwd=tmp_path)
    assert "Traceback" not in r.stderr and r.returncode in (0, 1)
    assert "warning: gains.law.u_d = 0.6 m/s is above the wheel_speed_max = 0.5 m/s of robot 'pioneer-2dx'" in r.stderr


def test_every_listed_robot_is_usable_or_listed_with_why_not():
    r = run("robots")
    assert r.returncode == 0
    assert "amigobot: no side-looking sonar pair on left and right" in r.stdout
    assert "use simulate --controller true" in r.stdout
    s = run("simulate", "--robot", "amigobot", "--controller", "true", "--duration", "2")
    assert s.returncode in (0, 1) and "controller TrueStateController" in s.stdout, s.stderr


def test_atomic_write_error_names_the_target_not_the_temporary_file(tmp_path):
    from corridornav.analysis._io import atomic_write_text

    (tmp_path / "f").write_text("a file, not a directory")
    with pytest.raises(OSError, match=r"cannot write '.*f/x\.json'") as e:
        atomic_write_text(tmp_path / "f" / "x.json", "{}")
    assert ".tmp" not in str(e.value)


def test_config_reads_are_bounded_in_size(tmp_path):
    from corridornav.analysis import ConfigError
    from corridornav.analysis._io import read_config_file

    p = tmp_path / "g.toml"
    p.write_text("x = 1\n" * 100)
    assert read_config_file(p, "gains", max_bytes=600) == "x = 1\n" * 100
    with pytest.raises(ConfigError, match=r"gains: expected a TOML file of at most 599 bytes"):
        read_config_file(p, "gains", max_bytes=599)
    with pytest.raises(ConfigError, match=r"gains: expected a regular TOML file, got '/dev/zero'"):
        read_config_file("/dev/zero", "gains")
    p.write_bytes(b"\xff\xfe")
    with pytest.raises(ConfigError, match=r"gains: expected a UTF-8 TOML file"):
        read_config_file(p, "gains")


def test_memory_estimate_refuses_before_allocating():
    from corridornav.analysis import ConfigError
    from corridornav.design import load_robot
    from corridornav.sim.runner import check_memory, memory_estimate

    robot = load_robot("pioneer-2dx")
    assert memory_estimate(1, 901, 16) < 2**20  # one paper-corridor run: well under a MiB
    check_memory(48, 90.0, robot)
    with pytest.raises(ConfigError, match=r"simulate: expected a run that fits in 2 GiB .* over duration 1e\+09 s"):
        check_memory(1, 1e9, robot)
    with pytest.raises(ConfigError, match=r"at most \d+ robot\(s\) of this duration fit"):
        check_memory(100_000, 90.0, robot)
