"""``corridornav campaign``: exit codes, what it writes, bad input, an interrupt that keeps the partial result."""

import json
import subprocess
import sys
import tempfile

import numpy as np
import pytest
from corridornav.analysis import load_gains

from corridornav import _cli_campaign
from corridornav.cli import main

SHORT = ["--maps", "paper-corridor-clear", "--duration", "4", "--runs", "4"]


def _fast_gains(tmp_path):
    """The paper's gains at twice the cruise speed: the robots hit the first obstacle of paper-corridor at ~9 s."""
    from corridornav.analysis import gains_to_toml

    p = tmp_path / "fast.toml"
    p.write_text(gains_to_toml(load_gains("paper").replace(name="fast", u_d=0.6)))
    return p


def test_claim_fails_on_too_few_runs_and_holds_at_a_loose_target(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["campaign", *SHORT, "--out", str(out)]) == 1  # 4 runs cannot show 1 %
    text = capsys.readouterr().out
    assert "paper-corridor-clear" in text and "N = 4, c = 0" in text and "FAILS (method statistical)" in text
    data = json.loads((out / "claim.json").read_text())
    ev = data["claim"]["evidence"]
    assert data["claim"]["method"] == "statistical" and ev["runs"] == 4 and ev["failures"] == 0
    assert ev["upper_bound"] == pytest.approx(1 - 0.05 ** 0.25) and data["partial"] is False
    assert json.loads((out / "failures.json").read_text()) == []
    # 4 runs, each on a layout of its own (the built-in one, then its one obstacle moved and resized)
    assert ev["variants_per_map"] is None and ev["layouts"] == ["paper-corridor-clear"] + [f"paper-corridor-clear~{k}"
                                                                                         for k in (1, 2, 3)]
    # 1 - 0.05^(1/4) = 0.527 <= 0.6: holds, exit 0; the rerun into its own directory is accepted
    assert main(["campaign", *SHORT, "--safety-target", "0.6", "--out", str(out)]) == 0
    assert "holds (method statistical)" in capsys.readouterr().out


def test_failing_runs_are_written_with_their_traces(tmp_path, capsys):
    out = tmp_path / "f"
    rc = main(["campaign", "--gains", str(_fast_gains(tmp_path)), "--maps", "paper-corridor", "--runs", "3",
               "--duration", "12", "--seed", "1", "--out", str(out), "--json"])
    data = json.loads(capsys.readouterr().out)
    fails = json.loads((out / "failures.json").read_text())
    assert rc == 1 and data["claim"]["evidence"]["failures"] == len(fails) >= 1
    # 3 runs, each on a layout of its own, named in the claim
    assert data["claim"]["evidence"]["layouts"] == ["paper-corridor", "paper-corridor~1", "paper-corridor~2"]
    assert "3 runs on 3 obstacle layouts" in data["claim"]["detail"]
    assert all(f["status"] in ("collision", "diverged") and f["phase"] for f in fails)
    first = fails[0]
    trace = np.load(out / "failures" / f"run-{first['index']:06d}.npz")
    assert trace["t"][-1] == pytest.approx(first["t_end"], abs=0.11)  # the collision ends the recorded run
    manifest = json.loads((out / ".corridornav-out.json").read_text())["files"]
    assert set(manifest) >= {"claim.json", "failures.json", f"failures/run-{first['index']:06d}.npz"}


def test_the_chunk_default_in_the_help_is_the_campaigns(capsys):
    """``--help`` is built without importing the campaign module (lazy imports): the default it states must still be
    the one ``run_campaigns`` uses."""
    from corridornav.verification.campaign import DEFAULT_CHUNK

    with pytest.raises(SystemExit) as info:
        main(["campaign", "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert f"robots per chunk (default {DEFAULT_CHUNK}, DEFAULT_CHUNK" in text


def test_threads_give_the_same_campaign(capsys):
    """``--threads 1`` (one chunk after the other) and ``--threads 2``: the same claim and campaign, and the executor
    line says which ran."""
    out = {}
    for t in ("1", "2"):
        main(["campaign", *SHORT, "--chunk", "1", "--threads", t, "--json"])
        out[t] = json.loads(capsys.readouterr().out)
    assert out["1"]["executor"] == "in-process (1 thread)" and out["2"]["executor"] == "in-process (2 threads)"
    assert out["1"]["claim"] == out["2"]["claim"] and out["1"]["campaign"] == out["2"]["campaign"]


def test_interrupt_writes_the_partial_result(tmp_path, capsys, monkeypatch):
    real = _cli_campaign._progress

    def interrupting(stream):
        show, calls = real(stream), []

        def progress(text):
            show(text)
            calls.append(text)
            if len(calls) == 2:
                raise KeyboardInterrupt

        return progress

    monkeypatch.setattr(_cli_campaign, "_progress", interrupting)
    out = tmp_path / "p"
    rc = main(["campaign", "--maps", "paper-corridor-clear", "--duration", "3", "--runs", "6", "--chunk", "2",
               "--variants", "1", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == _cli_campaign.EXIT_INTERRUPTED == 130
    assert cap.out.startswith("PARTIAL (interrupted after 4 of 6 runs)") and "N = 4" in cap.out
    assert "interrupted; the result above is partial (4 of 6 runs)" in cap.err
    data = json.loads((out / "claim.json").read_text())
    assert data["partial"] is True and data["claim"]["evidence"]["runs"] == 4
    assert data["claim"]["evidence"]["runs_planned"] == 6 and "partial campaign" in data["claim"]["detail"]


@pytest.mark.parametrize(("args", "message"), [
    (["--maps", "paper-corridor,atlantis"], r"--maps: unknown map 'atlantis'; expected built-in scenarios"),
    (["--runs", "0"], r"campaign --runs: expected an integer of at least 1"),
    (["--chunk", "-3"], r"campaign --chunk: expected an integer of at least 1"),
    (["--threads", "0"], r"campaign --threads: expected an integer of at least 1"),
    (["--variants", "0"], r"campaign --variants: expected an integer of at least 1"),
    (["--scheduler", "localhost:8786"], r"--scheduler: expected a Dask scheduler address tcp://HOST:PORT"),
    (["--scheduler", "tcp://127.0.0.1:70000"], r"--scheduler: expected a Dask scheduler address"),
    (["--safety-target", "1.5"], r"campaign --safety-target: expected a probability in \(0, 1\)"),
    (["--gains", "no-such-gains"], r"gain set|gains"),
])
def test_bad_input_is_one_line_exit_2(args, message, capsys):
    with pytest.raises(SystemExit) as info:
        rc = main(["campaign", *args])
        raise SystemExit(rc)
    err = capsys.readouterr().err
    assert info.value.code == 2 and "Traceback" not in err
    import re

    assert re.search(message, err), err
    assert len([ln for ln in err.splitlines() if ln.startswith("corridornav")]) == 1


def test_unreachable_scheduler_exit_2(capsys):
    pytest.importorskip("distributed")
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rc = main(["campaign", *SHORT, "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and f"campaign --scheduler: no Dask scheduler answered at tcp://127.0.0.1:{port} within 1 s" in err
    assert "Traceback" not in err


def test_out_dir_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "foreign.txt").write_text("mine")
    assert main(["campaign", *SHORT, "--out", str(tmp_path)]) == 2
    assert "campaign --out" in capsys.readouterr().err and not (tmp_path / "claim.json").exists()


@pytest.mark.slow
def test_ctrl_c_in_a_real_process_keeps_the_partial_result(tmp_path):
    """SIGINT to a running ``corridornav campaign``: exit 130, the partial claim written and said to be partial."""
    import signal
    import time

    out = tmp_path / "sig"
    cmd = [sys.executable, "-m", "corridornav", "campaign", "--maps", "paper-corridor-clear", "--duration", "20",
           "--runs", "400", "--chunk", "4", "--out", str(out)]
    # a pytest-xdist worker may run with SIGINT ignored, which a child inherits (Python then installs no
    # KeyboardInterrupt handler): start the child with the default disposition
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tempfile.gettempdir(),
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert p.stderr is not None
        deadline = time.monotonic() + 120
        while " (2/" not in p.stderr.readline():  # two chunks done
            assert p.poll() is None and time.monotonic() < deadline
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, stderr
    assert stdout.startswith("PARTIAL (interrupted after") and "partial" in stderr
    data = json.loads((out / "claim.json").read_text())
    assert data["partial"] is True and 8 <= data["claim"]["evidence"]["runs"] < 400
