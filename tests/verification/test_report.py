import json
import os
import shutil

import pytest
from corridornav.analysis import Claim
from corridornav.verification.report import (
    Figure,
    Paragraph,
    Section,
    Table,
    VerdictBox,
    build_document,
    provenance_table,
    render_html,
    render_markdown,
    verdict_of,
    write_report,
)
from corridornav.verification.safety import undecided_safety_claim
from corridornav.verification.verify import with_claim

from corridornav import load_gains, load_robot, verify


@pytest.fixture(scope="module")
def paper_doc():
    rep = verify(load_gains("paper"), load_robot("pioneer-2dx"))
    return rep, build_document(rep, command="corridornav verify --html r.html")


def test_sections_and_claims_present(paper_doc):
    rep, doc = paper_doc
    html = render_html(doc)
    for title in ("1. Robot", "2. Verdict table", "3. The proof", "4. The certified region", "5. Linearised",
                  "6. Simulation evidence", "8. Reproduction"):
        assert title in html
    for c in rep.claims:
        assert c.id in html
    assert "0.007198" in html  # the omega_bound margin
    assert "FAILS" in html  # the avoidance-inclusive bound
    assert html.count("data:image/png;base64,") == len(doc.figures) >= 1
    assert "http://" not in html and "https://" not in html  # self-contained


def _every_claim_required(rep):
    return rep.__class__(robot=rep.robot, gains=rep.gains, limits=rep.limits, meta=rep.meta,
                         claims=tuple(c.__class__(**{**c.__dict__, "required": True}) for c in rep.claims))


def test_superseded_sufficient_condition_is_reported_not_required(paper_doc):
    rep, doc = paper_doc
    # the paper's gains: eq. (8)'s avoidance-inclusive budget fails, the tight turn_rate_limit holds
    eq8 = rep.claim("omega_bound_with_avoidance")
    assert not eq8.holds and not eq8.required and rep.claim("turn_rate_limit").holds
    assert "Not required: turn_rate_limit proves" in eq8.detail
    verdict = next(s for s in doc.sections if s.id == "verdicts")
    table = next(b for b in verdict.blocks if isinstance(b, Table))
    assert [r[1] for r in table.rows if r[0] == "omega_bound_with_avoidance"] == ["fails (not required)"]
    assert verdict_of(rep).verdict == "undecided"  # no campaign: not a pass, and no required claim fails
    assert verdict_of(_every_claim_required(rep)).verdict == "fail"


def test_failing_claim_first(paper_doc):
    rep, _ = paper_doc
    rep = _every_claim_required(rep)
    doc = build_document(rep, command="corridornav verify --html r.html")
    verdict = next(s for s in doc.sections if s.id == "verdicts")
    table = next(b for b in verdict.blocks if isinstance(b, Table))
    first_rows = [r[1] for r in table.rows]
    n_fail = sum(not c.holds for c in rep.claims)
    assert first_rows[:n_fail] == ["FAILS"] * n_fail and "FAILS" not in first_rows[n_fail:]
    box = doc.sections[0].blocks[0]
    assert doc.sections[0].id == "summary" and isinstance(box, VerdictBox) and box.verdict.verdict == "fail"


def test_markdown_and_json_same_content(tmp_path, paper_doc):
    rep, doc = paper_doc
    paths = write_report(doc, html_path=tmp_path / "r.html", md_path=tmp_path / "r.md", json_path=tmp_path / "r.json")
    assert all(p.exists() for p in paths)
    md = (tmp_path / "r.md").read_text()
    data = json.loads((tmp_path / "r.json").read_text())
    assert [c["id"] for c in data["claims"]] == [c.id for c in rep.claims]
    for c in rep.claims:
        assert c.id in md
    _, files = render_markdown(doc, "r_figures")
    for rel in files:
        assert (tmp_path / rel).exists() and rel in md


def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser")


def test_html_renders_in_headless_chromium(tmp_path, paper_doc):
    exe = _chromium()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("CI must have Debian's chromium (installed by .ci/run)")
        pytest.skip("chromium is not installed on this machine (apt-get install chromium); CI runs this test")
    from playwright.sync_api import sync_playwright

    _, doc = paper_doc
    page_path = tmp_path / "r.html"
    write_report(doc, html_path=page_path)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=[
            "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
            "--disable-component-update", "--disable-sync"])
        page = browser.new_page()
        errors = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(page_path.as_uri())
        images = page.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth])")
        page.screenshot(path=str(tmp_path / "shot.png"), full_page=True)
        browser.close()
    assert len(images) == len(doc.figures)
    assert all(done and width > 0 for done, width in images), images
    assert errors == []
    assert (tmp_path / "shot.png").stat().st_size > 10000


@pytest.mark.slow
def test_verify_cli_html(tmp_path):
    from corridornav.cli import main

    rc = main(["verify", "--html", str(tmp_path / "r.html"), "--md", str(tmp_path / "r.md")])
    assert rc in (0, 1)
    assert (tmp_path / "r.html").read_text().startswith("<!DOCTYPE html>")
    assert (tmp_path / "r_figures" / "phase_plane.png").exists()


def _safety(holds, runs, failures, bound, target=0.01):
    return Claim(id="deployed_safety", statement="s", holds=holds, margin=target - bound, method="statistical",
                 detail="d", evidence={"runs": runs, "failures": failures, "upper_bound": bound, "target": target,
                                       "runs_needed_without_failure": 299})


def _all_analytic_hold(rep):
    return rep.__class__(robot=rep.robot, gains=rep.gains, limits=rep.limits, meta=rep.meta,
                         claims=tuple(c.__class__(**{**c.__dict__, "holds": True}) for c in rep.claims))


def test_first_screen_leads_with_deployed_safety(paper_doc):
    rep, _ = paper_doc
    ok = _all_analytic_hold(rep)
    doc = build_document(with_claim(ok, _safety(True, 300, 0, 0.00994)), settling=(28.0, 56.2))
    box = doc.sections[0].blocks[0]
    assert isinstance(box, VerdictBox)
    v = box.verdict
    assert v.verdict == "pass"
    assert v.numbers[0][0].startswith("Deployed safety") and "N = 300" in v.numbers[0][1] and "c = 0" in v.numbers[0][1]
    assert v.numbers[1][0] == "Analytic claims" and "2x faster" in v.numbers[2][1]
    html = render_html(doc)
    i_safety, i_claims = html.index("Deployed safety"), html.index("Analytic claims")
    assert html.index('class="verdict pass"') < i_safety < i_claims < html.index("settling")
    assert i_safety < html.index("1. Robot")  # the first screen, before any table


def test_verdict_fail_and_undecided(paper_doc):
    rep, _ = paper_doc
    ok = _all_analytic_hold(rep)
    assert verdict_of(with_claim(ok, _safety(False, 300, 4, 0.03))).verdict == "fail"
    und = verdict_of(with_claim(ok, _safety(False, 100, 0, 0.0295)))
    assert und.verdict == "undecided" and "299" in " ".join(und.next_steps)
    assert verdict_of(with_claim(ok, undecided_safety_claim(0.01))).verdict == "undecided"
    assert verdict_of(ok).verdict == "undecided"  # no campaign at all: safety is not shown
    # an analytic failure is a failure whatever the campaign says
    assert verdict_of(with_claim(_every_claim_required(rep), _safety(True, 300, 0, 0.00994))).verdict == "fail"
    slower = verdict_of(with_claim(ok, _safety(True, 300, 0, 0.00994)), settling=(64.8, 56.2))
    assert "slower than" in slower.numbers[2][1]
    html = render_html(build_document(with_claim(ok, _safety(False, 300, 4, 0.03))))
    assert 'class="verdict fail"' in html


def test_a_pass_headline_names_the_claims_not_required(paper_doc):
    """A pass with a superseded sufficient condition failing says "every required claim" and names it; with every
    claim holding it says "every claim holds"."""
    rep, _ = paper_doc
    ok = _all_analytic_hold(rep)
    safe = _safety(True, 300, 0, 0.00994)
    assert verdict_of(with_claim(ok, safe)).headline == "PASS: every claim holds, deployed safety included"
    optional = next(c for c in ok.claims if not c.required)
    sup = ok.__class__(robot=ok.robot, gains=ok.gains, limits=ok.limits, meta=ok.meta,
                       claims=tuple(c.__class__(**{**c.__dict__, "holds": c.id != optional.id}) for c in ok.claims))
    v = verdict_of(with_claim(sup, safe))
    assert v.verdict == "pass"
    assert v.headline.startswith("PASS: every required claim holds, deployed safety included (not required: ")
    assert optional.id in v.headline


def test_provenance_is_a_table_not_json():
    t = provenance_table({"tuner": {"stage": "casadi", "objective": "settling"}, "slices": [1, 2, 3], "n": 3})
    assert ("tuner.stage", "casadi") in t.rows and ("slices", "1, 2, 3") in t.rows
    rep = verify(load_gains("paper"), load_robot("pioneer-2dx"))
    doc = build_document(rep, provenance={"tuner": {"stage": "casadi"}})
    s1 = next(s for s in doc.sections if s.id == "robot")
    assert any(isinstance(b, Table) and b.header == ("item", "value") for b in s1.blocks)
    assert "{" not in "".join(b.text for b in s1.blocks if isinstance(b, Paragraph))


def test_markdown_image_links_with_spaces(tmp_path):
    s = Section("x", "X").add(Figure("phase plane", "cap", b"\x89PNG"))
    from corridornav.verification.report import ReportDocument

    doc = ReportDocument(title="t", sections=[s], data={})
    text, files = render_markdown(doc, "my report_figures")
    assert "](my%20report_figures/phase%20plane.png)" in text
    assert list(files) == ["my report_figures/phase plane.png"]


def test_blocks_are_typed_and_checked():
    with pytest.raises(TypeError, match=r"Section\.add: expected a report block, got tuple"):
        Section("x", "X").add(("p", "text"))
    with pytest.raises(ValueError, match=r"Table.rows\[0\]: expected 2 values, got 1"):
        Table(("a", "b"), ((1,),))
