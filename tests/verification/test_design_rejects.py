"""``corridornav design`` rejects a candidate that passes every analytic claim but collides in simulation.

The campaign map is a corridor closed by a box across its whole width (no gain set can pass it), the candidate
list is the tuner's single caution-0.4 design (every required analytic claim holds for it: checked here, not
assumed), so the only evidence against it is the campaign: ``design`` must exit 1 and say where it failed
(map, obstacle, phase).
"""

import json
from pathlib import Path

import pytest
from corridornav.verification import design_job

from corridornav.cli import main

BLOCKED = """\
name = "blocked-corridor"
description = "A 1.40 m corridor closed by a box across its whole width at x = 4 m: no gain set can pass"
mode = "corridor"
branch = "straight"
width = 1.4
duration = 40.0
reference = [[0.3, 0], [9.7, 0]]
wall_chains = [[[0, -0.7], [0, 0.7], [10, 0.7], [10, -0.7], [0, -0.7]]]

[start]
x = 0.5
y = 0.0
heading_deg = 0

[goal]
x = 9.2
y = 0
radius = 0.4

[[obstacle]]
shape = "polygon"
points = [[4.0, -0.7], [4.3, -0.7], [4.3, 0.7], [4.0, 0.7]]
"""


@pytest.fixture
def blocked_campaign(tmp_path, monkeypatch):
    """Campaign on the blocked corridor only, one design candidate, one built-in scenario (to keep it short)."""
    path = tmp_path / "blocked.toml"
    path.write_text(BLOCKED)
    spec_for = design_job.campaign_spec_for
    monkeypatch.setattr(design_job, "campaign_spec_for",
                        lambda task, robot, **kw: spec_for(task, robot, maps=(str(path),), variants=1, **kw))
    monkeypatch.setattr(design_job, "DESIGN_CAUTIONS", (0.4,))
    scen = design_job.run_scenarios
    monkeypatch.setattr(design_job, "run_scenarios",
                        lambda g, robot, seed=0: scen(g, robot, names=["paper-corridor"], seed=seed))
    return path


@pytest.mark.slow
def test_design_rejects_a_candidate_that_collides_in_simulation(blocked_campaign, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["design", "--out", str(out), "--campaign", "6", "--quiet"])
    term = capsys.readouterr().out
    data = json.loads((out / "report.json").read_text())
    claims = {c["id"]: c for c in data["claims"]}
    # the candidate passes every required analytic claim: only the simulation can reject it
    assert all(c["holds"] or not c["required"] for cid, c in claims.items() if cid != "deployed_safety")
    # (the avoidance's speed governor stops some robots before the box: those run out of time, the rest touch it)
    n_fail = claims["deployed_safety"]["evidence"]["failures"]
    assert not claims["deployed_safety"]["holds"] and 1 <= n_fail <= 6
    assert rc == 1 and not data["all_hold"]
    sel = data["selection"]["by_campaign"]
    assert sel["qualified"] is False and sel["conflicts"] == ["deployed_safety"]
    # it says why: the map, what was touched, and in which phase
    why = sel["summary"]
    assert "collision bound" in why and f"{n_fail} collisions in 6 runs" in why
    assert Path(str(blocked_campaign)).name in why and "polygon[0]" in why and "(obstacle pass)" in why
    assert "polygon[0]" in term and "obstacle pass" in term
    assert any("avoidance" in r for r in sel["relax"])
