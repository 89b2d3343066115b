"""Report sections for the simulation evidence: scenario runs, the campaign, the empirical region, the comparison.

The numbers come from :mod:`corridornav.verification.campaign` (typed results); this module only
turns them into :class:`~corridornav.verification.report.Section` s with human labels and units.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from corridornav.design import RobotProfile
from corridornav.sim import SimResult, plot_batch, plot_run

from .campaign import CampaignResult, sub_batch
from .figures import png_bytes
from .report import Figure, Section

__all__ = ["SCENARIO_HEADER", "campaign_rows", "campaign_section", "comparison_section", "evidence_sections",
           "failure_rows", "scenario_row"]

SCENARIO_HEADER = ["scenario", "end", "collision", "min clearance [m]", "max |omega| [rad/s]", "omega_max [rad/s]",
                   "RMS x_tilde [m]", "RMS estimate error x [m]", "RMS estimate error phi [deg]", "distance [m]"]

CAMPAIGN_HEADER = ["map", "runs", "reached goal [%]", "collisions without fault", "collisions with fault",
                   "faults overlapping a hazard", "median min clearance [m]", "min clearance [m]"]

FAILURE_HEADER = ["map (layout)", "seed", "start x_tilde [m]", "start phi [deg]", "end", "time [s]", "position [m]",
                  "phase", "sonar fault [s]"]


def _metric(m: Any, key: str) -> Any:
    v = m.get(key) if isinstance(m, Mapping) else getattr(m, key, None)
    return v


def _estimation_rms(r: SimResult) -> tuple[float, float]:
    ok = np.all(np.isfinite(r.estimate), axis=1) & np.all(np.isfinite(r.state), axis=1)
    if not np.any(ok):
        return math.nan, math.nan
    e = r.estimate[ok] - r.state[ok]
    e[:, 1] = (e[:, 1] + np.pi) % (2 * np.pi) - np.pi
    return float(np.sqrt(np.mean(e[:, 0] ** 2))), float(np.sqrt(np.mean(e[:, 1] ** 2)))


def scenario_row(name: str, r: SimResult, omega_max: float) -> list[Any]:
    """One row of :data:`SCENARIO_HEADER` for a scenario run."""
    m = r.metrics
    ex, ep = _estimation_rms(r)
    return [name, r.status, "yes" if _metric(m, "collision") else "no", _metric(m, "min_clearance"),
            _metric(m, "max_abs_omega"), omega_max, _metric(m, "rms_lateral_error"), ex,
            math.degrees(ep) if math.isfinite(ep) else ep, _metric(m, "distance")]


def campaign_rows(c: CampaignResult) -> list[list[Any]]:
    """Per-map rows of :data:`CAMPAIGN_HEADER`, then the total."""
    rows = []
    for f in c.per_map.values():
        rows.append([f.map, f.runs, 100 * f.success_rate, f.collisions_no_fault, f.collisions_fault,
                     f"{f.fault_overlaps}/{f.faulted}", f.median_min_clearance, f.min_clearance])
    faulted = sum(r.fault is not None for r in c.runs)
    over = sum(r.fault_overlapped for r in c.runs)
    mins = [r.min_clearance for r in c.runs if math.isfinite(r.min_clearance)]
    rows.append(["all maps", c.n_runs, 100 * c.success_rate, c.collisions_no_fault, c.collisions_fault,
                 f"{over}/{faulted}", c.median_min_clearance, min(mins) if mins else math.nan])
    return rows


def failure_rows(c: CampaignResult, limit: int = 25) -> list[list[Any]]:
    """The first ``limit`` failed runs as rows of :data:`FAILURE_HEADER`."""
    return [[f"{r.map} ({r.layout})", r.seed, r.x0, math.degrees(r.phi0), r.status, r.t_end,
             f"({r.position[0]:.2f}, {r.position[1]:.2f})", r.phase,
             "-" if r.fault is None else f"{r.fault[0]:.1f}-{r.fault[1]:.1f}"] for r in c.failures[:limit]]


def campaign_section(c: CampaignResult, title: str, sid: str = "campaign", figures: bool = True) -> Section:
    """A campaign as a report section: the spec, per-map figures, the failed runs, the worst run's figure."""
    s = Section(sid, title)
    sp = c.spec
    ob = sp.obstacles
    per = "a fresh obstacle layout per run" if sp.variants is None else f"{sp.variants} obstacle layouts per map"
    s.p(f"{c.n_runs} runs over {len(sp.maps)} maps ({', '.join(sp.maps)}), seed {sp.seed}. Starts uniform on "
        f"|x_tilde|/{sp.envelope[0]:.3g} m + |phi|/{math.degrees(sp.envelope[1]):.3g} deg <= 1 (clipped to each map's "
        f"clearance); {per} (the built-in one, then obstacles moved up to "
        f"{ob.along:g} m along and {ob.across:g} m across the path and scaled by {ob.scale[0]:g}-{ob.scale[1]:g}); "
        f"{100 * sp.fault_share:g} % of robots lose every side sonar for {sp.fault_duration:g} s, "
        f"{100 * sp.hazard_timed_share:g} % of those timed to an obstacle or corner pass; sensor noise, specular "
        "sonar, dropouts, odometry errors and slip on. The same draws for every gain set (common random numbers).")
    s.table(CAMPAIGN_HEADER, campaign_rows(c))
    if c.failures:
        s.p(f"{len(c.failures)} runs failed; the first {min(25, len(c.failures))} below (seed: the run's simulator "
            "seed; with its layout, start state and fault window it reproduces the run; runs/campaign.json lists every run):")
        s.table(FAILURE_HEADER, failure_rows(c))
    else:
        s.p("No run failed.")
    if figures and c.traces:
        sc, batch, rows, _ = max(c.traces, key=lambda t: len(t[2]))
        s.figure(Figure(f"{sid}_paths", f"Campaign on {sc.name}: paths overlaid (collisions marked) and distributions",
                        png_bytes(plot_batch(sub_batch(batch, rows), scenario=sc))))
        w = c.worst()
        layout = next(t[0] for t in c.traces if t[0].name == w.layout)
        s.p(f"Worst run: {w.map} layout {w.layout}, seed {w.seed} (start x_tilde = {w.x0:.3f} m, phi = "
            f"{math.degrees(w.phi0):.2f} deg), end {w.status} at t = {w.t_end:.1f} s, min clearance {w.min_clearance:.3f} m"
            + (f", {w.phase}" if w.phase else "") + ".")
        s.figure(Figure(f"{sid}_worst", "The campaign's worst run", png_bytes(plot_run(c.trace(w.index), scenario=layout))))
    return s


def evidence_sections(gains: Any, robot: RobotProfile, scenarios: dict[str, SimResult], campaign: CampaignResult | None,
                      roa: dict[str, np.ndarray] | None) -> list[Section]:
    """Report sections (6.x) for the scenario runs, the campaign and the empirical region."""
    out = []
    s = Section("scenarios", "6.1 Built-in scenarios (estimated-state controller, realistic sensors)")
    s.table(SCENARIO_HEADER, [scenario_row(k, r, robot.omega_max) for k, r in scenarios.items()])
    for name, label in (("paper-corridor", "Fig. 8/9 style: the corridor run"),
                        ("paper-wall-following", "Fig. 10/11 style: wall following")):
        if name in scenarios:
            s.figure(Figure(f"run_{name}", f"{label} ({name}): path with the robot every 5 s, sonar reconstruction "
                            "(grey), true and estimated error states", png_bytes(plot_run(scenarios[name]))))
    out.append(s)
    if campaign is not None:
        out.append(campaign_section(campaign, f"6.2 Simulation campaign ({campaign.n_runs} robots, "
                                    f"{len(campaign.spec.maps)} maps): the evidence of deployed_safety"))
    if roa is not None:
        e = Section("roa", "6.3 Empirical region of attraction")
        e.p(f"{int(np.sum(roa['ok']))} of {roa['ok'].size} grid states converge while keeping wall clearance and sonar "
            "validity (continuous loop, batch ROA sampler); they are drawn on the phase plane of section 4 beside the "
            "certified set.")
        out.append(e)
    return out


def comparison_section(rows: list[tuple[str, Any, Any]], paper_scenarios: dict[str, SimResult] | None = None,
                       omega_max: float = math.nan, paper_campaign: CampaignResult | None = None) -> Section:
    """Section 7: ``(quantity, tuned value, paper value)`` rows, the paper's gains on every scenario and campaign."""
    s = Section("comparison", "7. Comparison with the paper's gains on the same evidence")
    s.table(["quantity", "designed gains", "paper's gains"], [[q, a, b] for q, a, b in rows])
    if paper_scenarios:
        s.p("The paper's gains on the same scenarios and seeds:")
        s.table(SCENARIO_HEADER, [scenario_row(k, r, omega_max) for k, r in paper_scenarios.items()])
    if paper_campaign is not None:
        s.p("The paper's gains on the same campaign draws (common random numbers):")
        s.table(CAMPAIGN_HEADER, campaign_rows(paper_campaign))
    return s
