"""The verification report: one document rendered as self-contained HTML, Markdown and JSON.

A :class:`ReportDocument` is a list of :class:`Section` s made of typed, frozen blocks
(:class:`Paragraph`, :class:`Preformatted`, :class:`Table`, :class:`Figure`, :class:`VerdictBox`).
:func:`build_document` makes the analysis sections from a
:class:`~corridornav.verification.verify.Report`; callers add simulation evidence and comparison
sections. The first screen is the verdict (:func:`verdict_of`): deployed safety first, then the
analytic claims, then settling against the paper's gains; failing claims follow with their
counterexamples.
"""

from __future__ import annotations

import base64
import html
import math
import os
import platform
import shlex
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from corridornav.analysis import certify_region
from corridornav.analysis._io import atomic_write_bytes
from corridornav.analysis.claims import METHODS, Claim
from corridornav.analysis.jsonio import dumps_json, to_jsonable

from .figures import phase_plane_figure
from .safety import SAFETY_CLAIM_ID
from .verify import Report

__all__ = [
    "Block",
    "Figure",
    "Paragraph",
    "Preformatted",
    "ReportDocument",
    "Section",
    "Table",
    "Verdict",
    "VerdictBox",
    "build_document",
    "proof_steps",
    "render_html",
    "render_markdown",
    "verdict_of",
    "write_report",
]


@dataclass(frozen=True)
class Figure:
    """A PNG figure with a file-safe name and a caption."""

    name: str
    caption: str
    png: bytes


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of plain text."""

    text: str


@dataclass(frozen=True)
class Preformatted:
    """Text shown as is (monospace): pretty-printed expressions, counterexamples."""

    text: str


@dataclass(frozen=True)
class Table:
    """A table: column headers (human labels with their unit in brackets) and rows of values.

    Values are formatted by the renderer (floats to 4 significant digits, booleans as yes/no,
    ``None`` as ``-``); the strings ``"holds"`` and ``"FAILS"`` are coloured in HTML.
    """

    header: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "header", tuple(str(h) for h in self.header))
        rows = tuple(tuple(r) for r in self.rows)
        bad = [i for i, r in enumerate(rows) if len(r) != len(self.header)]
        if bad:
            raise ValueError(f"Table.rows[{bad[0]}]: expected {len(self.header)} values, got {len(rows[bad[0]])}")
        object.__setattr__(self, "rows", rows)


#: The three verdicts of a report's first screen.
VERDICTS = ("pass", "fail", "undecided")


@dataclass(frozen=True)
class Verdict:
    """What the first screen says: the verdict, the numbers that decide it (most decisive first), and what to do next.

    Attributes
    ----------
    verdict : {"pass", "fail", "undecided"}
    headline : str
    numbers : tuple of (str, str)
        ``(label, value)`` pairs, deployed safety first, then the analytic claims, then settling.
    next_steps : tuple of str
    """

    verdict: str
    headline: str
    numbers: tuple[tuple[str, str], ...]
    next_steps: tuple[str, ...]

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"Verdict.verdict: expected one of {', '.join(VERDICTS)}, got {self.verdict!r}")


@dataclass(frozen=True)
class VerdictBox:
    """The coloured verdict block at the top of a report."""

    verdict: Verdict


#: A report block.
Block = Paragraph | Preformatted | Table | Figure | VerdictBox


@dataclass
class Section:
    """A titled part of the report made of typed :data:`Block` s (built with the chainable helpers)."""

    id: str
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, block: Block) -> Section:
        if not isinstance(block, (Paragraph, Preformatted, Table, Figure, VerdictBox)):
            raise TypeError(f"Section.add: expected a report block, got {type(block).__name__}")
        self.blocks.append(block)
        return self

    def p(self, text: str) -> Section:
        return self.add(Paragraph(text))

    def pre(self, text: str) -> Section:
        return self.add(Preformatted(text))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Section:
        return self.add(Table(tuple(header), tuple(tuple(r) for r in rows)))

    def figure(self, fig: Figure) -> Section:
        return self.add(fig)


@dataclass
class ReportDocument:
    """The whole report: title, sections, and the machine-readable data (``report.json``)."""

    title: str
    sections: list[Section]
    data: dict[str, Any]

    @property
    def figures(self) -> list[Figure]:
        return [b for s in self.sections for b in s.blocks if isinstance(b, Figure)]


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return str(v) if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


# ------------------------------------------------------------------------------------ the verdict
def _safety_numbers(safety: Claim | None) -> tuple[str, str]:
    if safety is None or safety.evidence.get("undecided"):
        return ("Deployed safety (simulation campaign)", "not run")
    ev = safety.evidence
    rel = "<=" if safety.holds else ">"
    return ("Deployed safety (simulation campaign)",
            f"collision bound {_fmt(ev['upper_bound'])} {rel} target {_fmt(ev['target'])} "
            f"(95 % Clopper-Pearson; N = {ev['runs']} runs, c = {ev['failures']} failures)")


def verdict_of(report: Report, settling: tuple[float, float] | None = None) -> Verdict:
    """The first screen's verdict: deployed safety, then the analytic claims, then settling against the paper.

    Parameters
    ----------
    report : Report
        Its claims; ``deployed_safety`` among them if a campaign was run.
    settling : (float, float), optional, s
        2 % settling time from the envelope's worst state, these gains and the paper's.

    Returns
    -------
    Verdict
        ``pass`` when every required claim holds (deployed safety included; the headline names the claims not
        required, sufficient conditions a stronger proof supersedes); ``fail`` when an analytic claim fails
        or the campaign saw failures that push its bound above the target; ``undecided`` when the
        analytic claims hold but the campaign was not run or was too small to show the target.
    """
    safety = next((c for c in report.claims if c.id == SAFETY_CLAIM_ID), None)
    analytic = [c for c in report.claims if c.id != SAFETY_CLAIM_ID]
    failing = [c for c in analytic if not c.holds and c.required]
    superseded = [c for c in analytic if not c.holds and not c.required]
    numbers = [_safety_numbers(safety),
               ("Analytic claims", f"{len(analytic) - len(failing) - len(superseded)} of {len(analytic)} hold"
                + (f" (failing: {', '.join(c.id for c in failing)})" if failing else "")
                + (f"; not required: {', '.join(c.id for c in superseded)} (superseded by turn_rate_limit)"
                   if superseded else ""))]
    if settling is not None and all(math.isfinite(v) for v in settling):
        a, b = settling
        word = f"{b / a:.2g}x faster than" if a < b else (f"{a / b:.2g}x slower than" if a > b else "as fast as")
        numbers.append(("2 % settling from the envelope's worst state", f"{a:.3g} s, {word} the paper's gains ({b:.3g} s)"))
    need = (safety.evidence.get("runs_needed_without_failure") if safety is not None else None) or 299
    steps: list[str] = []
    if failing:
        verdict = "fail"
        steps.append("Read the failing claims in section 2 and relax the task or re-tune (each claim says what binds).")
    if safety is None or safety.evidence.get("undecided"):
        verdict = verdict if failing else "undecided"
        steps.append(f"Run the simulation campaign with at least {need} runs (corridornav design --campaign {need}).")
    elif not safety.holds and safety.evidence.get("failures", 0) == 0:
        verdict = verdict if failing else "undecided"
        steps.append(f"No failure yet, but too few runs: use at least {need} (corridornav design --campaign {need}).")
    elif not safety.holds:
        verdict = "fail"
        steps.append("Do not deploy: inspect the failed runs in section 6.2 (map, layout, seed, time, position, phase; "
                     "every run in runs/campaign.json) and fix what fails there before re-running.")
    elif not failing:
        verdict = "pass"
        steps.append("Deploy gains.toml; re-run this job after any change of robot, task or controller stack.")
    headline = {"pass": ("PASS: every required claim holds, deployed safety included (not required: "
                         + ", ".join(c.id for c in superseded) + ", superseded)") if superseded
                else "PASS: every claim holds, deployed safety included",
                "fail": "FAIL: do not deploy these gains",
                "undecided": "UNDECIDED: the analytic claims hold, deployed safety is not shown"}[verdict]
    return Verdict(verdict=verdict, headline=headline, numbers=tuple(numbers), next_steps=tuple(steps))


def _flatten(prefix: str, v: Any, out: list[tuple[str, str]], limit: int = 160) -> None:
    if isinstance(v, Mapping) and v:
        for k, x in v.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), x, out, limit)
        return
    if isinstance(v, (list, tuple)) and v and all(isinstance(x, Mapping) for x in v):
        for i, x in enumerate(v):
            _flatten(f"{prefix}[{i}]", x, out, limit)
        return
    text = _fmt(v) if not isinstance(v, (list, tuple)) else ", ".join(_fmt(x) for x in v)
    out.append((prefix, text if len(text) <= limit else text[: limit - 3] + "..."))


def provenance_table(prov: Mapping[str, Any]) -> Table:
    """Provenance of the gains as a two-column table (nested keys joined by dots, long values cut)."""
    rows: list[tuple[str, str]] = []
    _flatten("", to_jsonable(dict(prov)), rows)
    return Table(("item", "value"), tuple(rows))


def proof_steps(report: Report) -> list[tuple[str, str]]:
    """The proof, step by step, as ``(explanation, pretty-printed sympy expression)`` pairs."""
    import sympy as sp
    from corridornav.analysis import law
    from corridornav.analysis.backend import SYMPY
    from corridornav.analysis.proofs import symbols

    S = symbols()
    p, x, phi = S.p, S.x, S.phi
    def pretty(e: Any) -> str:
        return sp.pretty(e, use_unicode=True, wrap_line=False)

    V = law.lyapunov(x, phi, p, SYMPY)
    kphi = law.k_phi(phi, p, SYMPY)
    u0 = law.linear_speed(x, sp.Integer(0), p, SYMPY, clip=False)
    phidot0 = sp.simplify(law.turn_rate(x, sp.Integer(0), u0, p, SYMPY))
    w_sym = law.turn_rate(x, phi, S.U, p, SYMPY)
    steps = [
        ("1. Lyapunov candidate (eq. 5) with the integral in closed form; positive definite and radially unbounded "
         "because s - a2 ln(1 + s/a2) has derivative s/(a2 + s) > 0:", pretty(sp.Eq(sp.Symbol("V"), V))),
        ("2. Along the closed loop (eq. 4), for any u >= 0, grad V . f simplifies to (eq. 6), which is <= 0:",
         pretty(sp.Eq(sp.Symbol("dV/dt"), -kphi * phi**2))),
        ("3. LaSalle: dV/dt = 0 only on phi = 0, where the heading equation reduces to the expression below. It vanishes "
         "at x = 0 and also where u = u_d - k|x| = 0: extra equilibria at |x| = u_d/k, so convergence is certified on "
         "{V < V(u_d/k, 0)} only (global only if k = 0).",
         pretty(sp.Eq(sp.Symbol("dphi/dt|_(phi=0)"), phidot0))),
        ("4. Turn-rate bound (eq. 8): omega is the expression below; each factor is below 1 in magnitude and "
         "0 <= u <= u_d, so |omega| < k1 + k2 u_d.",
         pretty(sp.Eq(sp.Symbol("omega"), w_sym))),
        ("5. With the avoidance term (eq. 11) and |psi| <= a/K from the first-order impedance filter:",
         "|omega + omega_p| < k₁ + k₂·u_d + max_{|psi| <= a/K} |k_psi·psi + gamma·sin(psi)·cos(psi)|"),
    ]
    return steps


def _summary_section(report: Report, settling: tuple[float, float] | None) -> Section:
    """The first screen: the coloured verdict, the deciding numbers, what to do next, then each failing claim."""
    s0 = Section("summary", "Verdict at a glance")
    s0.add(VerdictBox(verdict_of(report, settling)))
    safety = [c for c in report.claims if c.id == SAFETY_CLAIM_ID]
    failing = [c for c in safety + [c for c in report.claims if c.id != SAFETY_CLAIM_ID] if not c.holds]
    for c in failing:
        undecided = c.id == SAFETY_CLAIM_ID and c.evidence.get("failures", 0) == 0
        s0.p(f"{'UNDECIDED' if undecided else 'FAILS'} {c.id}: {c.detail}")
        if c.counterexample:
            s0.pre("counterexample: " + dumps_json(c.counterexample, indent=1))
    return s0


def _robot_section(report: Report, prov: Mapping[str, Any]) -> Section:
    g, r, lim = report.gains, report.robot, report.limits
    s1 = Section("robot", "1. Robot, task, limits and gains")
    s1.table(["robot", "turn-rate limit omega_max [rad/s]", "wheel speed limit [m/s]", "track [m]",
              "footprint radius [m]", "control period dt [s]", "sonars", "sonar validity angle [deg]"],
             [[r.name, r.omega_max, r.wheel_speed_max, r.track_width, r.footprint_radius, r.dt, r.sonar.n,
               math.degrees(r.sonar.validity_angle)]])
    env = report.meta.get("envelope")
    s1.table(["corridor width [m]", "wall clearance [m]", "initial-error envelope"],
             [[report.meta.get("corridor_width"), lim.clearance,
               "-" if not env else f"|x_tilde| <= {env[0]:.3g} m, |phi| <= {math.degrees(env[1]):.3g} deg"]])
    s1.table(["gain set", "k1 [rad/s]", "k2 [rad/(m s)]", "a1 [rad]", "a2 [m]", "k [1/s]", "u_d [m/s]", "k_psi [1/s]",
              "gamma [1/s]", "B [s]", "K", "a [rad]", "d_min [m]", "d_max [m]"],
             [[g.name, g.k1, g.k2, g.a1, g.a2, g.k, g.u_d, g.k_psi, g.gamma, g.B, g.K, g.a, g.d_min, g.d_max]])
    if prov:
        s1.p("Provenance of the gains:")
        s1.add(provenance_table(prov))
    return s1


def _verdict_table_section(claims: list[Claim]) -> Section:
    s2 = Section("verdicts", "2. Verdict table")
    s2.p("Failing claims first. Methods: " + "; ".join(f"{k}: {v}" for k, v in METHODS.items()) + ".")
    ordered = [c for c in claims if not c.holds] + [c for c in claims if c.holds]
    s2.table(["claim", "verdict", "margin (claim's unit)", "method", "assumes"],
             [[c.id, "holds" if c.holds else ("FAILS" if c.required else "fails (not required)"), c.margin, c.method,
               "; ".join(c.assumptions) or "-"] for c in ordered])
    for c in ordered:
        s2.p(f"{c.id}: {c.statement}. {c.detail}")
    return s2


def _analysis_sections(report: Report, empirical_roa: dict[str, Any] | None) -> list[Section]:
    g, lim = report.gains, report.limits
    s3 = Section("proof", "3. The proof, step by step")
    for text, expr in proof_steps(report):
        s3.p(text)
        s3.pre(expr)
    s4 = Section("region", "4. The certified region")
    reg = certify_region(g, lim)
    s4.p(f"Largest sublevel set {{V <= c}} inside every constraint: c = {reg.c:.5g}, bound by {reg.binding}; it reaches "
         f"|x_tilde| <= {reg.x_extent:.4g} m and |phi| <= {math.degrees(reg.phi_extent):.3g} deg.")
    s4.table(["constraint", "level of V it allows"], [[k, v] for k, v in reg.levels.items()])
    cap = "Phase plane: level sets of V, constraint boundaries, the certified set (green), sampled trajectories"
    if empirical_roa is not None:
        cap += ", and simulated initial states (converged / failed) from the batch simulator"
    s4.figure(Figure("phase_plane", cap, phase_plane_figure(g, lim, empirical_roa)))
    s5 = Section("linear", "5. Linearised and sampled-data analysis")
    for cid in ("linearisation", "sampled_data_decrease"):
        try:
            c = report.claim(cid)
        except KeyError:
            s5.p(f"{cid}: not checked in this report.")
            continue
        s5.p(f"{cid} ({'holds' if c.holds else 'FAILS'}, {c.method}): {c.detail}")
    return [s3, s4, s5]


def build_document(
    report: Report,
    *,
    provenance: dict[str, Any] | None = None,
    evidence: list[Section] | None = None,
    comparison: Section | None = None,
    empirical_roa: dict[str, Any] | None = None,
    command: str | None = None,
    title: str | None = None,
    settling: tuple[float, float] | None = None,
) -> ReportDocument:
    """Assemble the report's sections from a :class:`Report` and optional simulation evidence.

    The first section ("Verdict at a glance") leads with deployed safety (the ``deployed_safety``
    claim: bound, N, c), then the analytic claims, then settling against the paper's gains
    (:func:`verdict_of`).

    Parameters
    ----------
    report : Report
        The claims.
    provenance : dict, optional
        How the gains were obtained (tuner output); defaults to ``report.gains.provenance``.
    evidence : list of Section, optional
        Simulation evidence (section 6).
    comparison : Section, optional
        Comparison with the paper's gains (section 7).
    empirical_roa : dict, optional
        ``{"x0", "phi0", "ok"}`` arrays for the phase-plane figure.
    command : str, optional
        The exact command that produced the report (default: this process's argv).
    title : str, optional
    settling : (float, float), optional, s
        Settling times of these gains and of the paper's, for the first screen.
    """
    g, r = report.gains, report.robot
    cmd = command or " ".join(shlex.quote(a) for a in ["corridornav", *sys.argv[1:]])
    prov = provenance if provenance is not None else dict(g.provenance)
    secs = [_summary_section(report, settling), _robot_section(report, prov), _verdict_table_section(list(report.claims)),
            *_analysis_sections(report, empirical_roa)]
    s6 = Section("simulation", "6. Simulation evidence")
    if evidence:
        secs.append(s6.p("Closed-loop simulation with the estimated-state controller (evidence, not proof)."))
        secs.extend(evidence)
    else:
        secs.append(s6.p("No simulation was run for this report (use `corridornav design` for the full campaign)."))
    if comparison is not None:
        secs.append(comparison)
    s8 = Section("reproduction", "8. Reproduction")
    s8.table(["package", "version"], [[k, v] for k, v in report.meta.get("versions", {}).items()])
    s8.table(["seed", "platform", "command"], [[report.meta.get("seed"), platform.platform(), cmd]])
    secs.append(s8)
    verdict = verdict_of(report, settling)
    data = {"title": title or f"corridornav report: gains {g.name!r} on {r.name!r}", **report.to_dict(),
            "verdict": {"verdict": verdict.verdict, "headline": verdict.headline,
                        "numbers": [list(n) for n in verdict.numbers], "next_steps": list(verdict.next_steps)},
            "provenance": to_jsonable(prov), "command": cmd,
            "sections": [{"id": s.id, "title": s.title} for s in secs]}
    return ReportDocument(title=data["title"], sections=secs, data=data)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;
max-width:1200px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ddd;padding-bottom:.2em;margin-top:1.8em}
.tablewrap{max-width:100%;overflow-x:auto}
table{border-collapse:collapse;margin:.6em 0;font-size:.88em}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
td{overflow-wrap:anywhere;max-width:38em}th{background:#f3f3f3;max-width:12em}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.85em}
td.holds{background:#e3f4e6;color:#17662f;font-weight:600}td.FAILS{background:#fbe3e1;color:#a2281c;font-weight:700}
figure{margin:1em 0}figcaption{font-size:.85em;color:#555}img{max-width:100%}
.verdict{border:3px solid;padding:.6em 1.1em;border-radius:8px;margin:.8em 0}
.verdict h3{margin:.1em 0 .4em 0;font-size:1.35em}
.verdict.pass{border-color:#2e8b47;background:#e9f7ec}.verdict.pass h3{color:#17662f}
.verdict.fail{border-color:#c0392b;background:#fdecea}.verdict.fail h3{color:#a2281c}
.verdict.undecided{border-color:#d68910;background:#fef5e7}.verdict.undecided h3{color:#9a6008}
.verdict dl{display:grid;grid-template-columns:max-content 1fr;gap:.2em 1em;margin:.3em 0}.verdict dt{font-weight:600}
"""


def _html_block(b: Block) -> str:
    e = html.escape
    if isinstance(b, Paragraph):
        return f"<p>{e(b.text)}</p>"
    if isinstance(b, Preformatted):
        return f"<pre>{e(b.text)}</pre>"
    if isinstance(b, Table):
        out = ['<div class="tablewrap"><table><thead><tr>' + "".join(f"<th>{e(h)}</th>" for h in b.header)
               + "</tr></thead><tbody>"]
        for row in b.rows:
            cells = [f'<td{f" class={v}" if v in ("holds", "FAILS") else ""}>{e(_fmt(v))}</td>' for v in row]
            out.append("<tr>" + "".join(cells) + "</tr>")
        return "\n".join(out) + "\n</tbody></table></div>"
    if isinstance(b, Figure):
        data = base64.b64encode(b.png).decode("ascii")
        return (f'<figure><img alt="{e(b.caption)}" data-figure="{e(b.name)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{e(b.caption)}</figcaption></figure>")
    v = b.verdict
    nums = "".join(f"<dt>{e(k)}</dt><dd>{e(x)}</dd>" for k, x in v.numbers)
    nxt = "".join(f"<li>{e(t)}</li>" for t in v.next_steps)
    return (f'<div class="verdict {v.verdict}" data-verdict="{v.verdict}"><h3>{e(v.headline)}</h3><dl>{nums}</dl>'
            f"<p><strong>Next:</strong></p><ul>{nxt}</ul></div>")


def render_html(doc: ReportDocument) -> str:
    """One self-contained HTML page (figures embedded as data URIs, no network, no scripts)."""
    e = html.escape
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           '<meta name="viewport" content="width=device-width, initial-scale=1">',
           f"<title>{e(doc.title)}</title><style>{_CSS}</style></head><body>", f"<h1>{e(doc.title)}</h1>"]
    for s in doc.sections:
        out.append(f'<section id="{e(s.id)}"><h2>{e(s.title)}</h2>')
        out.extend(_html_block(b) for b in s.blocks)
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _md_block(b: Block, figure_dir: str, files: dict[str, bytes]) -> list[str]:
    if isinstance(b, Paragraph):
        return [b.text, ""]
    if isinstance(b, Preformatted):
        return ["```", b.text, "```", ""]
    if isinstance(b, Table):
        lines = ["| " + " | ".join(h.replace("|", "\\|") for h in b.header) + " |", "|" + "---|" * len(b.header)]
        lines += ["| " + " | ".join(_fmt(v).replace("|", "\\|") for v in row) + " |" for row in b.rows]
        return [*lines, ""]
    if isinstance(b, Figure):
        rel = f"{figure_dir}/{b.name}.png"
        files[rel] = b.png
        return [f"![{b.caption}]({quote(rel)})", "", f"*{b.caption}*", ""]
    v = b.verdict
    lines = [f"> **Verdict: {v.headline}**", ">"]
    lines += [f"> - **{k}**: {x}" for k, x in v.numbers]
    lines += [">", "> **Next:** " + " ".join(v.next_steps), ""]
    return lines


def render_markdown(doc: ReportDocument, figure_dir: str) -> tuple[str, dict[str, bytes]]:
    """Markdown text referencing ``figure_dir/<name>.png`` (percent-encoded, so paths with spaces work),
    and the figure files to write."""
    lines = [f"# {doc.title}", ""]
    files: dict[str, bytes] = {}
    for s in doc.sections:
        lines += [f"## {s.title}", ""]
        for b in s.blocks:
            lines += _md_block(b, figure_dir, files)
    return "\n".join(lines), files


def write_report(doc: ReportDocument, *, html_path: str | os.PathLike[str] | None = None,
                 md_path: str | os.PathLike[str] | None = None,
                 json_path: str | os.PathLike[str] | None = None) -> list[Path]:
    """Write the requested renderings, each atomically; Markdown figures go to ``<md stem>_figures/``."""
    written: list[Path] = []
    rendered: list[tuple[Path, bytes]] = []
    if html_path is not None:
        rendered.append((Path(html_path), render_html(doc).encode("utf-8")))
    if md_path is not None:
        mdp = Path(md_path)
        text, files = render_markdown(doc, f"{mdp.stem}_figures")
        for rel, data in files.items():
            rendered.append((mdp.parent / rel, data))
        rendered.append((mdp, text.encode("utf-8")))
    if json_path is not None:
        rendered.append((Path(json_path), dumps_json(doc.data).encode("utf-8")))
    # every rendering is produced before anything is written: a failure leaves no half-written report
    for path, data in rendered:
        path.parent.mkdir(parents=True, exist_ok=True)
        written.append(atomic_write_bytes(path, data))
    return written
