"""The main job: robot -> tuned gains -> every claim -> simulation evidence -> report.

:func:`run_design` tunes the gains for a robot and task (:func:`corridornav.design.tune_gains`),
verifies every claim (:func:`corridornav.verification.verify`), runs the built-in scenarios and the
simulation campaign (:mod:`corridornav.verification.campaign`, both gain sets on the same draws)
whose ``deployed_safety`` claim counts like every other claim, compares with the paper's gains on the
same evidence, and writes ``gains.toml``, ``report.html``, ``report.md`` (+ figures),
``report.json`` and the run data into a directory. Nothing is written until everything has been
computed; files are moved in atomically.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from corridornav.analysis import load_gains
from corridornav.analysis._io import ConfigError, atomic_write_text
from corridornav.analysis.jsonio import dumps_json
from corridornav.design import RobotProfile, Task, TuneResult, write_gains
from corridornav.design.errors import DesignInfeasibleError

from .campaign import CampaignResult, campaign_spec_for, empirical_roa, narrowest_corner, run_scenarios
from .evidence import comparison_section, evidence_sections
from .executor import ProcessExecutor
from .outdir import OutputDir, check_output_dir_path, claim_output_dir
from .report import ReportDocument, Verdict, build_document, verdict_of, write_report
from .safety import deployed_safety_claim, undecided_safety_claim
from .selection import Selection, SpecCampaign, select_design
from .verify import Report, verify, with_claim

__all__ = ["DesignOutcome", "Progress", "check_output_dir", "run_design"]

#: Runs of the default campaign: 300 failure-free runs show a 1 % collision bound at 95 % (299 needed).
DEFAULT_CAMPAIGN = 300
#: The largest campaign ``design`` accepts (memory grows linearly with the runs).
MAX_CAMPAIGN = 5000
#: The candidates ``design`` proposes: eq. (9)'s caution levels (the smallest ``k`` as a fraction of ``u_d`` slowed
#: at the wall clearance) and the avoidance's d_max (m). No ``caution = 0``: ``k = 0`` (no slow-down off the centre
#: line, what the ideal-loop settling objective prefers) loses the wall-following corner in the deployed loop, and
#: ``d_max = 1.5 m`` makes the walls ahead of the L-turn, the T-junction and the wall-following corner repel the
#: robot early; see docs/tuning.md ("What keeps the speed in the deployed loop").
DESIGN_CAUTIONS = (0.2, 0.4)
DESIGN_D_MAX = (1.0,)


class Progress:
    """Step progress on stderr: a bar with the step name and elapsed time (plain lines when not a tty)."""

    def __init__(self, total: int, stream: Any = None, enabled: bool = True) -> None:
        self.total, self.done = total, 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def step(self, name: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        w = 24
        fill = int(w * self.done / self.total)
        line = f"[{'#' * fill}{'.' * (w - fill)}] {self.done}/{self.total} {name} ({time.perf_counter() - self.t0:.1f} s)"
        if self.tty:
            self.stream.write("\r\033[K" + line)
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def note(self, text: str) -> None:
        if self.enabled and self.tty:
            self.stream.write("\r\033[K" + text)
            self.stream.flush()


@dataclass
class DesignOutcome:
    """What :func:`run_design` produced."""

    tune: TuneResult
    report: Report
    paper_report: Report
    document: ReportDocument
    files: list[Path] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)
    settling: tuple[float, float] | None = None
    candidates: tuple[Any, ...] = ()
    selection: Any = None

    @property
    def all_hold(self) -> bool:
        """Every claim holds, ``deployed_safety`` included: the exit status of ``corridornav design``."""
        return self.report.all_hold

    @property
    def verdict(self) -> Verdict:
        """The first screen's verdict (deployed safety, analytic claims, settling)."""
        return verdict_of(self.report, self.settling)


def check_output_dir(out_dir: str | os.PathLike[str], *, force: bool = False) -> Path:
    """Fail early (before any work) when the output directory cannot receive the job's files.

    See :func:`corridornav.verification.outdir.check_output_dir_path`: an empty path, a file, a directory
    the tool did not write or whose files were edited since (unless ``force``) are refused; nothing is
    created.
    """
    return check_output_dir_path(out_dir, "design --out", force=force)


def _fmt_settle(values: Any) -> float:
    try:
        return float(max(values))
    except (TypeError, ValueError):
        return math.nan


def _settling(tuned: TuneResult) -> tuple[float, float]:
    """2 % settling from the envelope's worst state (s): the designed gains and the paper's."""
    return _fmt_settle(tuned.settling.get("tuned")), _fmt_settle(tuned.settling.get("paper"))


def _count_holds(r: Report) -> str:
    return f"{sum(c.holds for c in r.claims)}/{len(r.claims)}"


def _comparison_rows(rep: Report, paper_rep: Report, tuned: TuneResult, scen: dict[str, Any], scen_p: dict[str, Any],
                     camp: CampaignResult | None, camp_p: CampaignResult | None) -> list[tuple[str, Any, Any]]:
    def no_collision(sc: dict[str, Any]) -> str:
        return f"{sum(r.status != 'collision' for r in sc.values())}/{len(sc)}"

    rows: list[tuple[str, Any, Any]] = []
    if camp is not None and camp_p is not None:
        rows += [
            ("campaign collision bound, 95 % Clopper-Pearson (per run)", camp.upper_bound(), camp_p.upper_bound()),
            ("campaign runs / failures", f"{camp.n_runs} / {camp.n_failures}", f"{camp_p.n_runs} / {camp_p.n_failures}"),
            ("campaign success (goal reached) [%]", 100 * camp.success_rate, 100 * camp_p.success_rate),
            ("campaign collisions without / with an injected fault", f"{camp.collisions_no_fault} / {camp.collisions_fault}",
             f"{camp_p.collisions_no_fault} / {camp_p.collisions_fault}"),
            ("campaign median minimum clearance [m]", camp.median_min_clearance, camp_p.median_min_clearance),
        ]
    rows += [
        ("claims holding", _count_holds(rep), _count_holds(paper_rep)),
        ("2 % settling from the envelope's worst state [s] (sampled nonlinear loop)",
         _fmt_settle(tuned.settling.get("tuned")), _fmt_settle(tuned.settling.get("paper"))),
        ("certified level c of V", rep.claim("certified_region").margin, paper_rep.claim("certified_region").margin),
        ("turn-rate margin (tight) [rad/s]", rep.claim("turn_rate_limit").margin, paper_rep.claim("turn_rate_limit").margin),
        ("built-in scenarios without collision", no_collision(scen), no_collision(scen_p)),
    ]
    return rows


def _stage_and_move(out: Path, tuned: TuneResult, doc: ReportDocument, scen: dict[str, Any],
                    camps: list[CampaignResult]) -> list[Path]:
    """Write everything into a staging directory beside the target, then move the files in."""
    stage = Path(tempfile.mkdtemp(prefix=".corridornav-design-", dir=out))
    try:
        write_gains(tuned, stage / "gains.toml")
        write_report(doc, html_path=stage / "report.html", md_path=stage / "report.md", json_path=stage / "report.json")
        runs = stage / "runs"
        runs.mkdir()
        for k, r in scen.items():
            r.save(runs / f"scenario-{k}")
        if camps:
            body = {c.gains.name: {**c.to_dict(), "runs": [r.to_dict() for r in c.runs]} for c in camps}
            atomic_write_text(runs / "campaign.json", dumps_json(body, indent=1) + "\n")
            camps[0].trace(camps[0].worst().index).save(runs / "campaign-worst")
        atomic_write_text(runs / "tune.json", dumps_json(tuned.to_dict(), indent=1) + "\n")
        files = []
        for src in sorted(stage.rglob("*")):
            if src.is_file():
                dst = out / src.relative_to(stage)
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
                files.append(dst)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return files


def _document(rep: Report, paper_rep: Report, tuned: TuneResult, robot: RobotProfile, command: str | None,
              scenarios: tuple[dict[str, Any], dict[str, Any]],
              campaigns: tuple[CampaignResult | None, CampaignResult | None], roa: dict[str, Any]) -> ReportDocument:
    """The report of a design job, with its machine-readable data."""
    gains = tuned.gains
    scen, scen_p = scenarios
    camp, camp_p = campaigns
    rows = _comparison_rows(rep, paper_rep, tuned, scen, scen_p, camp, camp_p)
    settling = _settling(tuned)
    doc = build_document(rep, provenance=dict(gains.provenance), evidence=evidence_sections(gains, robot, scen, camp, roa),
                         comparison=comparison_section(rows, scen_p, robot.omega_max, camp_p), empirical_roa=roa,
                         command=command, title=f"corridornav design report: {gains.name!r} on {robot.name!r}",
                         settling=settling)
    doc.data["simulation"] = {
        "scenarios": {k: {"status": r.status, "metrics": r.metrics} for k, r in scen.items()},
        "scenarios_paper": {k: {"status": r.status, "metrics": r.metrics} for k, r in scen_p.items()},
        "campaign": None if camp is None else {**camp.summary(), "per_map": {k: v.to_dict() for k, v in camp.per_map.items()}},
        "campaign_paper": None if camp_p is None else camp_p.summary(),
        "empirical_roa": {"n": int(roa["ok"].size), "ok": int(np.sum(roa["ok"]))},
    }
    doc.data["tuning"] = tuned.to_dict()
    doc.data["comparison"] = [{"quantity": q, "tuned": a, "paper": b} for q, a, b in rows]
    return doc


def _failing_claims(rep: Report) -> tuple[str, ...]:
    """The required analytic claims of ``rep`` that do not hold, as short reasons (id, verdict, margin)."""
    return tuple(f"{c.id} {'is undecided' if c.verdict == 'undecided' else 'fails'} (margin {c.margin:.3g})"
                 for c in rep.claims if c.required and not c.holds)


@dataclass
class _Screen:
    """Verify a candidate's analytic claims once its campaign qualifies (:func:`select_design`'s ``screen``); the
    reports are kept by the gain set's identity so the chosen candidate's report is not computed twice."""

    robot: RobotProfile
    width: float
    envelope: tuple[float, float]
    seed: int
    note: Callable[[str], None]
    reports: dict[int, tuple[Any, Report]] = field(default_factory=dict)

    def report(self, gains: Any) -> Report:
        if id(gains) not in self.reports:
            self.note(f"verify {gains.name}")
            rep = verify(gains, self.robot, corridor_width=self.width, envelope=self.envelope, seed=self.seed)
            self.reports[id(gains)] = (gains, rep)  # keep gains alive so its id stays unique
        return self.reports[id(gains)][1]

    def __call__(self, gains: Any) -> tuple[str, ...]:
        return _failing_claims(self.report(gains))


def _choose(cands: list[Any], paper: Any, evaluator: SpecCampaign | None, screen: _Screen, seed: int,
            target: float) -> tuple[Any, Selection | dict[str, Any] | None]:
    """The candidate chosen, and the selection record.

    Candidates are taken fastest first; each runs its campaign (stopped once it cannot qualify), and one whose
    campaign qualifies is verified (every analytic claim) and dropped when a required claim fails.
    :func:`select_design` returns the first such candidate that verifies; when none does, the verified candidate
    with the lowest collision bound (then the fastest) is kept so the report can show it (the fastest candidate
    when none verifies), and the record carries the diagnosis (which candidates failed where in the campaign,
    which were dropped and why, what would relax it). Without a campaign (``evaluator`` None) the fastest verified
    candidate is kept.
    """
    if evaluator is None:
        return next((c for c in cands if not screen(c.gains)), cands[0]), None
    try:
        sel = select_design(cands, paper, evaluator, seed=seed, target=target, screen=screen)
    except DesignInfeasibleError as exc:
        return reported_candidate(cands, exc, screen), {"qualified": False, "diagnosis": exc.summary, **exc.to_dict()}
    return next(c for c in cands if c.gains is sel.gains), sel


def _screened(selection: Selection | dict[str, Any] | None, chosen: Any) -> int:
    """How many gain sets ran the campaign's draws to choose ``chosen`` (it included): the candidates whose campaign
    ran, the chosen one at least (the paper's gains only set the success to match and are not counted)."""
    if isinstance(selection, Selection):
        ran = [v.name for v in selection.verdicts if v.runs > 0]
    elif isinstance(selection, dict):  # none qualified: the verdicts are in select_design's diagnosis
        diag = selection.get("diagnosis")
        ran = [v.get("name") for v in (diag.get("candidates", ()) if isinstance(diag, dict) else ()) if v.get("runs", 0) > 0]
    else:
        return 1
    return max(1, len(set(ran) | {chosen.name}))


def reported_candidate(cands: Sequence[Any], exc: DesignInfeasibleError, screen: Callable[[Any], Sequence[str]]) -> Any:
    """The candidate a design none of whose candidates qualifies reports: the lowest bound of the campaigns as run
    (``exc.diagnosis`` of :func:`select_design`; a candidate's campaign stops once it cannot qualify), then the
    fastest, among those that verify (``screen`` empty); the fastest candidate when none verifies. Its campaign is
    then run in full for the report."""
    ran = {v["name"]: v["collision_bound_95"] for v in exc.diagnosis.get("candidates", ())}
    order = sorted(cands, key=lambda c: (ran.get(c.name, 1.0), c.settling))
    return next((c for c in order if not screen(c.gains)), cands[0])


def design_candidates(robot: RobotProfile, task: Task, *, campaign: bool = True, seed: int = 0,
                      objective: str = "settling", progress: Callable[[str], None] | None = None) -> list[Any]:
    """The candidates ``corridornav design`` proposes (``benchmarks/bench_tune.py`` uses the same), fastest first.

    :func:`corridornav.design.tuning.candidates.tune_candidates` with :data:`DESIGN_CAUTIONS`, :data:`DESIGN_D_MAX`,
    every candidate (not the Pareto front), the line search toward the trajectory sonar bound, and the corner bound
    at the narrowest corner the design is judged on: with a campaign, its maps' (wall following at ``d_wall = 0.5`` m
    is a 1.0 m corner, narrower than the 1.40 m corridor), unless the task names its own ``corner_width``.
    """
    from corridornav.design.tuning.candidates import tune_candidates

    corner = narrowest_corner(campaign_spec_for(task, robot, runs=1, seed=seed)) if campaign else None
    design_task = task if task.corner_width is not None or corner is None else task.replace(
        corner_width=min(corner, task.corner_width_for(robot)))
    return tune_candidates(robot, design_task, cautions=DESIGN_CAUTIONS, d_maxes=DESIGN_D_MAX, pareto=False,
                           objective=objective, progress=progress, line_search=True)


def _job(item: tuple[str, tuple[Any, ...]]) -> Any:
    """One unit of the design's work on a worker process: ``("verify", (gains, robot, width, envelope, seed))`` -> a
    :class:`~corridornav.verification.verify.Report`, ``("scenario", (gains, robot, name, seed))`` -> a SimResult."""
    kind, args = item
    if kind == "verify":
        gains, robot, width, env, seed = args
        return verify(gains, robot, corridor_width=width, envelope=env, seed=seed)
    gains, robot, name, seed = args
    return run_scenarios(gains, robot, names=[name], seed=seed)[name]


def _scenario_items(gains: Any, robot: RobotProfile, seed: int) -> list[tuple[str, tuple[Any, ...]]]:
    from corridornav.sim import builtin_scenarios

    return [("scenario", (gains, robot, name, seed)) for name in builtin_scenarios()]


def _scenarios_from(items: Sequence[tuple[str, tuple[Any, ...]]], results: dict[int, Any]) -> dict[str, Any]:
    """``{scenario name: SimResult}`` in the items' order (the order :func:`run_scenarios` gives)."""
    return {item[1][2]: results[k] for k, item in enumerate(items)}


class _PaperInBackground:
    """The paper's campaign, verification and scenarios on the worker pool while the candidates are tuned.

    The tuner runs in this process on one core; the pool's workers take the paper's share of the work (none of it
    depends on the candidates) on the others. A thread of this process submits the items and collects the results
    (it waits on the pool, so it hardly competes with the tuner for the interpreter). The results equal the
    in-process ones: a campaign's records do not depend on the executor (tested), and verification and single
    runs are deterministic for their seed.
    """

    def __init__(self, pool: ProcessExecutor, evaluator: SpecCampaign, paper: Any, robot: RobotProfile, width: float,
                 env: tuple[float, float], seed: int) -> None:
        self.env = env
        self.timing: dict[str, float] = {}
        self.report: Report | None = None
        self.scenarios: dict[str, Any] = {}
        self._error: BaseException | None = None
        self._args = (pool, evaluator, paper, robot, width, env, seed)
        self._thread = threading.Thread(target=self._run, name="corridornav-design-paper", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        pool, evaluator, paper, robot, width, env, seed = self._args
        try:
            t = time.perf_counter()
            evaluator.prefetch([paper], seed)
            self.timing["campaign of the paper's gains (background)"] = time.perf_counter() - t
            t = time.perf_counter()
            items = [("verify", (paper, robot, width, env, seed)), *_scenario_items(paper, robot, seed)]
            results = dict(pool.run(_job, items))
            self.report = results[0]
            self.scenarios = _scenarios_from(items[1:], {k - 1: v for k, v in results.items() if k > 0})
            self.timing["verify paper gains, built-in scenarios (paper) (background)"] = time.perf_counter() - t
        except BaseException as exc:  # handed to the main thread by join()
            self._error = exc

    def join(self) -> None:
        """Wait for the work; re-raise in this thread what failed in the background."""
        self._thread.join()
        if self._error is not None:
            raise self._error


def campaign_workers(campaign: int, workers: int | None) -> int:
    """Worker processes for a design's campaigns (see :func:`run_design`).

    Raises
    ------
    ConfigError
        ``workers`` is not a positive integer.
    """
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"design --workers: expected a positive integer, got {workers!r}")
        return workers
    return min(os.cpu_count() or 1, 4) if campaign >= 100 else 1


def _check_args(campaign: Any, safety_target: Any) -> None:
    if isinstance(campaign, bool) or not isinstance(campaign, int) or campaign < 0:
        raise ConfigError(f"design --campaign: expected a non-negative integer, got {campaign!r}")
    if campaign > MAX_CAMPAIGN:
        raise ConfigError(f"design --campaign: expected at most {MAX_CAMPAIGN} runs (memory grows with the runs), "
                          f"got {campaign}")
    if safety_target is not None and (isinstance(safety_target, bool) or not isinstance(safety_target, (int, float))
                                      or not 0 < safety_target < 1):
        raise ConfigError(f"design --safety-target: expected a probability in (0, 1), got {safety_target!r}")


def run_design(
    robot: RobotProfile,
    task: Task,
    out_dir: str | os.PathLike[str],
    *,
    campaign: int = DEFAULT_CAMPAIGN,
    seed: int = 0,
    objective: str = "settling",
    command: str | None = None,
    progress: bool = True,
    safety_target: float | None = None,
    force: bool = False,
    workers: int | None = None,
) -> DesignOutcome:
    """Propose candidates, choose one by the campaign, verify, simulate, compare and write the report.

    The tuner proposes re-checked candidates (:func:`corridornav.design.tuning.candidates.tune_candidates`);
    every candidate and the paper's gains run the campaign on the same draws (common random numbers) and the
    fastest-settling candidate whose ``deployed_safety`` bound meets the target and whose success is at least
    the paper's is chosen (:func:`corridornav.verification.selection.select_design`). When none qualifies, the
    candidate with the lowest bound is reported, ``deployed_safety`` fails (exit status 1) and the report says
    which candidates failed where.

    The output directory is claimed for the run (:func:`corridornav.verification.outdir.claim_output_dir`):
    a directory the tool did not write, or whose files were edited since, is refused unless ``force``; a
    concurrent run into it is refused; the previous run's files that this run does not write are removed.

    Parameters
    ----------
    robot : RobotProfile
    task : Task
    out_dir : path
    campaign : int
        Runs of the simulation campaign (:func:`campaign_spec_for`); its ``deployed_safety`` claim
        counts like every other claim (0: not run, the claim is undecided and does not hold, and the fastest
        candidate is reported).
    seed : int
    objective : str
    command : str, optional
    progress : bool
    safety_target : float, optional
        Overrides the task's ``safety_target``.
    workers : int, optional
        Worker processes for the campaigns (:class:`corridornav.verification.executor.ProcessExecutor`; the records
        are the same in-process). Default: this machine's CPUs (at most 4) for campaigns of 100 runs or more, else 1
        (starting the workers costs more than a short campaign saves).
    force : bool

    Raises
    ------
    DesignInfeasibleError
        The task cannot be met on this robot (nothing is written).
    ConfigError
        Bad input (nothing is written).
    """
    _check_args(campaign, safety_target)
    n_workers = campaign_workers(campaign, workers)  # bad input fails before any work
    with claim_output_dir(out_dir, "design --out", force=force) as claim:
        return _run_design(robot, task, claim, campaign=campaign, seed=seed, objective=objective, command=command,
                           progress=progress, safety_target=safety_target, workers=n_workers)


def _run_design(robot: RobotProfile, task: Task, claim: OutputDir, *, campaign: int, seed: int, objective: str,
                command: str | None, progress: bool, safety_target: float | None, workers: int = 1) -> DesignOutcome:
    out = claim.path
    target = float(safety_target if safety_target is not None else task.safety_target)
    # The simulation evidence needs the deployable controller on this robot: check before any work.
    from corridornav.design import Controller

    try:
        Controller(load_gains("paper"), robot, mode="corridor")
    except (ValueError, ConfigError) as exc:  # a limit of the robot for this task, not bad input: exit 1, said why
        raise DesignInfeasibleError(
            f"robot {robot.name!r} cannot run the deployed stack (sonar/odometry estimator of eqs. 16-18), so no "
            f"campaign can show deployed_safety: {exc}", ("side_sonar_pair",),
            ("a robot profile with a side-looking sonar pair on each side (corridor mode)",
             "corridornav tune and corridornav verify work without it; corridornav simulate --controller true runs "
             "the law on the true state"), {"robot": robot.name}) from None
    prog = Progress(7, enabled=progress)
    timing: dict[str, float] = {}

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        t = time.perf_counter()
        value = fn()
        timing[name] = time.perf_counter() - t
        prog.step(name)
        return value

    paper = load_gains("paper")
    width = task.corridor_width if task.corridor_width is not None else 2 * (task.wall_distance or 0.5)
    evaluator = None
    pool = ProcessExecutor(workers) if campaign and workers > 1 else None
    if campaign:
        evaluator = SpecCampaign(robot, campaign_spec_for(task, robot, runs=campaign, seed=seed), executor=pool)
    background = None
    if pool is not None and evaluator is not None:
        from corridornav.design.tuning.constraints import resolve_spec

        spec0 = resolve_spec(robot, task)
        background = _PaperInBackground(pool, evaluator, paper, robot, width, (float(spec0.x0), float(spec0.phi0)), seed)
    try:
        cands = timed("tune candidates", lambda: design_candidates(robot, task, campaign=bool(campaign), seed=seed,
                                                                  objective=objective, progress=prog.note))
        if background is not None:
            t_wait = time.perf_counter()
            background.join()
            timing.update(background.timing)
            timing["waited for the background work"] = time.perf_counter() - t_wait
    except BaseException:
        if pool is not None:
            pool.close()
        raise
    if evaluator is not None:
        evaluator.progress = prog.note
    law = cands[0].tune
    env = (float(law.spec.x0), float(law.spec.phi0)) if law is not None else task.envelope(robot)  # the design's envelope
    screen = _Screen(robot, width, env, seed, prog.note)
    camp = camp_p = None
    scen: dict[str, Any] | None = None
    try:
        chosen, selection = timed(
            f"campaign the candidates ({campaign} runs each, stopped once one cannot qualify), verify the first that "
            "qualifies" if campaign
            else "verify candidates", lambda: _choose(cands, paper, evaluator, screen, seed, target))
        if evaluator is not None:
            camp_p = evaluator.prefetch([paper], seed)[0]
            if evaluator.has(chosen.gains, seed):  # a candidate never campaigned has none
                camp = evaluator.prefetch([chosen.gains], seed)[0]
        if chosen.tune is not None and pool is not None:
            items = _scenario_items(chosen.gains, robot, seed)  # the candidate's gains (its avoidance constants too)
            scen = timed("built-in scenarios (designed)", lambda: _scenarios_from(items, dict(pool.run(_job, items))))
    finally:
        if pool is not None:
            pool.close()
    tuned = replace(chosen.tune, gains=chosen.gains) if chosen.tune is not None else None
    if tuned is None:  # pragma: no cover - tune_candidates always records the law's design
        raise ConfigError("design: the chosen candidate carries no tuning record")
    gains = tuned.gains
    rep = screen.report(gains)  # verified before its campaign: reused
    if background is not None and background.env == env and background.report is not None:
        paper_rep = background.report
        prog.step("verify paper gains")
    else:  # the design's envelope is not the one the background verified against (not the case for a built-in task)
        paper_rep = timed("verify paper gains", lambda: verify(paper, robot, corridor_width=width, envelope=env, seed=seed))
    if background is not None:
        scen_p = background.scenarios
        prog.step("built-in scenarios (paper)")
    else:
        scen_p = timed("built-in scenarios (paper)", lambda: run_scenarios(paper, robot, seed=seed))
    if scen is None:
        scen = timed("built-in scenarios (designed)", lambda: run_scenarios(gains, robot, seed=seed))
    if camp_p is not None:
        paper_rep = with_claim(paper_rep, deployed_safety_claim(camp_p, target), camp_p)
    rep = with_claim(rep, deployed_safety_claim(camp, target, screened=_screened(selection, chosen)), camp) \
        if camp is not None else with_claim(rep, undecided_safety_claim(target))
    if camp_p is None:
        paper_rep = with_claim(paper_rep, undecided_safety_claim(target))
    roa = timed("empirical region of attraction", lambda: empirical_roa(gains, rep.limits))

    doc = _document(rep, paper_rep, tuned, robot, command, (scen, scen_p), (camp, camp_p), roa)
    doc.data["timing"] = timing
    doc.data["selection"] = {
        "candidates": [c.to_dict() for c in cands], "chosen": chosen.name,
        "by_campaign": None if selection is None else (selection.to_dict() if isinstance(selection, Selection)
                                                       else selection),
    }
    t = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    files = _stage_and_move(out, tuned, doc, scen, [c for c in (camp, camp_p) if c is not None])
    claim.commit([f.relative_to(out) for f in files])  # the manifest holds paths relative to the directory
    timing["write"] = time.perf_counter() - t
    prog.step("write report")
    return DesignOutcome(tune=tuned, report=rep, paper_report=paper_rep, document=doc, files=files, timing=timing,
                         settling=_settling(tuned), candidates=tuple(cands), selection=selection)
