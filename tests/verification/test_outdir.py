"""Output directories owned by the tool: refused when foreign or hand-edited, stale files removed, one run at a time."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from corridornav.analysis import ConfigError
from corridornav.verification.outdir import (
    MANIFEST_NAME,
    check_output_dir_path,
    check_output_file,
    claim_output_dir,
)


def write_run(path, files: dict[str, str], **kw):
    """A run of the tool writing ``files`` into ``path`` through the claim, as the design job does."""
    with claim_output_dir(path, **kw) as od:
        for rel, text in files.items():
            (path / rel).parent.mkdir(parents=True, exist_ok=True)
            (path / rel).write_text(text)
        return od.commit(list(files))


def test_first_run_writes_a_manifest_with_hashes(tmp_path):
    d = tmp_path / "out"
    write_run(d, {"gains.toml": "a", "runs/campaign.npz": "b"})
    m = json.loads((d / MANIFEST_NAME).read_text())
    assert m["tool"] == "corridornav" and set(m["files"]) == {"gains.toml", "runs/campaign.npz"}


def test_stale_files_of_the_previous_run_go_and_foreign_ones_stay(tmp_path):
    d = tmp_path / "out"
    write_run(d, {"gains.toml": "a", "runs/campaign.npz": "b", "runs/campaign.json": "c"})
    removed = write_run(d, {"gains.toml": "a2"})  # a rerun without a campaign
    assert sorted(p.name for p in removed) == ["campaign.json", "campaign.npz"]
    assert not (d / "runs").exists() and (d / "gains.toml").read_text() == "a2"
    (d / "mine.txt").write_text("keep")
    write_run(d, {"gains.toml": "a3"}, force=True)
    assert (d / "mine.txt").read_text() == "keep"  # force writes beside it, never removes it


def test_hand_edited_file_survives_a_refused_rerun(tmp_path):
    d = tmp_path / "out"
    write_run(d, {"gains.toml": "k1 = 0.5\n"})
    (d / "gains.toml").write_text("k1 = 0.55  # edited by hand\n")
    with pytest.raises(ConfigError, match=r"design --out: 'gains.toml' in .* was edited since corridornav wrote it"):
        write_run(d, {"gains.toml": "k1 = 0.6\n"})
    assert (d / "gains.toml").read_text() == "k1 = 0.55  # edited by hand\n"
    write_run(d, {"gains.toml": "k1 = 0.6\n"}, force=True)
    assert (d / "gains.toml").read_text() == "k1 = 0.6\n"


def test_foreign_directory_refused_unless_forced(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("x")
    with pytest.raises(ConfigError, match=r"exists, is not empty and was not written by corridornav .*--force"):
        check_output_dir_path(d)
    assert check_output_dir_path(d, force=True) == d
    with pytest.raises(ConfigError, match=r"design --out: expected a directory path, got ''"):
        check_output_dir_path("")
    with pytest.raises(ConfigError, match=r"expected a directory, got the file"):
        check_output_dir_path(d / "thesis.tex")


def test_untracked_file_in_an_owned_directory_is_refused(tmp_path):
    d = tmp_path / "out"
    write_run(d, {"gains.toml": "a"})
    (d / "notes.md").write_text("mine")
    with pytest.raises(ConfigError, match=r"holds 'notes.md', which corridornav did not write"):
        write_run(d, {"gains.toml": "b"})


def test_concurrent_claim_is_refused_and_released_after(tmp_path):
    d = tmp_path / "out"
    with claim_output_dir(d), pytest.raises(ConfigError, match=r"another corridornav run is writing into"), \
            claim_output_dir(d):
        pass
    with claim_output_dir(d) as od:  # released: claimable again
        od.commit([])


def test_concurrent_design_run_is_refused_fast(tmp_path):
    d = tmp_path / "out"
    with claim_output_dir(d):
        r = subprocess.run([sys.executable, "-m", "corridornav", "design", "--out", str(d), "--quiet"],
                           capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "design --out: another corridornav run is writing into" in r.stderr


def test_hand_edited_gains_survive_a_refused_design_rerun(tmp_path):
    d = tmp_path / "out"
    write_run(d, {"gains.toml": "name = 'tuned'\n"})
    (d / "gains.toml").write_text("name = 'mine'\n")
    r = subprocess.run([sys.executable, "-m", "corridornav", "design", "--out", str(d), "--quiet"],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and "was edited since corridornav wrote it" in r.stderr
    assert (d / "gains.toml").read_text() == "name = 'mine'\n"


def test_failed_claim_leaves_no_directory_behind(tmp_path):
    d = tmp_path / "a" / "b"
    with pytest.raises(RuntimeError), claim_output_dir(d):
        raise RuntimeError("the job failed")
    assert not (tmp_path / "a").exists()


def test_check_output_file_names_the_flag(tmp_path):
    assert check_output_file(None, "--json") is None
    assert check_output_file(tmp_path / "x.json", "--json", suffixes=(".json",)) == tmp_path / "x.json"
    with pytest.raises(ConfigError, match=r"--plot: expected a file name ending in .png, got"):
        check_output_file(tmp_path / "x.txt", "--plot", suffixes=(".png",))
    with pytest.raises(ConfigError, match=r"--json: expected a path in an existing directory"):
        check_output_file(tmp_path / "nope" / "x.json", "--json")
    with pytest.raises(ConfigError, match=r"--json: expected a file path, got ''"):
        check_output_file("", "--json")


def test_a_relative_out_is_written_once_with_relative_names(tmp_path, monkeypatch):
    # the design job's default --out is relative ("corridornav-design"): the files land there once, the manifest
    # lists them by their names inside it
    monkeypatch.chdir(tmp_path)
    write_run(Path("rel-out"), {"gains.toml": "a", "runs/campaign.json": "{}"})
    d = tmp_path / "rel-out"
    assert (d / "gains.toml").is_file() and not (d / "rel-out").exists()
    assert set(json.loads((d / MANIFEST_NAME).read_text())["files"]) == {"gains.toml", "runs/campaign.json"}


@pytest.mark.slow
@pytest.mark.xdist_group("design")
def test_design_rerun_into_a_relative_out_without_campaign_removes_the_campaign_files(default_design, tmp_path,
                                                                                       monkeypatch, capsys):
    # a design's directory (the shared one, with its campaign), re-run from its parent by a relative --out and
    # --campaign 0: the campaign's files go, the new ones land in it once and the manifest names them inside it
    # (the re-run tunes the candidates of one caution, not two, to keep it short)
    from corridornav.verification import design_job

    from corridornav.cli import main

    monkeypatch.setattr(design_job, "DESIGN_CAUTIONS", (0.4,))
    d = tmp_path / "rel-out"
    shutil.copytree(default_design[0], d)
    assert (d / "runs" / "campaign.json").exists()
    monkeypatch.chdir(tmp_path)
    rc = main(["design", "--out", "rel-out", "--quiet", "--campaign", "0"])
    assert rc == 1, capsys.readouterr().err  # --campaign 0: deployed_safety is undecided
    assert not (d / "runs" / "campaign.json").exists() and (d / "gains.toml").is_file() and not (d / "rel-out").exists()
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    assert "gains.toml" in manifest["files"] and "runs/campaign.json" not in manifest["files"]
    assert all(not k.startswith("rel-out") for k in manifest["files"])
