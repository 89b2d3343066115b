"""Campaign chunks and executors: a run's result depends on its seed only, not on N, the chunking or the executor."""

import subprocess
import sys
import tempfile

import numpy as np
import pytest
from corridornav.analysis._io import ConfigError
from corridornav.design.stack import Controller
from corridornav.sim import SimOptions, SonarFault, simulate_batch
from corridornav.sim.sonar import SonarOptions
from corridornav.verification.campaign import (
    CampaignInterrupted,
    CampaignSpec,
    campaign_chunks,
    run_campaigns,
)
from corridornav.verification.executor import (
    DaskExecutor,
    InProcessExecutor,
    MissingExtraError,
    check_scheduler_address,
    executor_for,
)
from corridornav.verification.safety import deployed_safety_claim

from corridornav import load_gains, load_robot

ROBOT = load_robot("pioneer-2dx")
PAPER = load_gains("paper")
STIFF = PAPER.replace(name="stiffer", k2=PAPER.k2 * 1.5)
# small and short: two maps, two layouts each, faults on half the robots (some during the 8 s)
SPEC = CampaignSpec(maps=("paper-corridor", "cluttered"), runs=10, seed=3, variants=2, duration=8.0, fault_share=0.5)
FIELDS = ("t", "pose", "state", "estimate", "u", "omega", "saturated", "odometry", "ranges", "fresh", "clearance")


def _records(res):
    return [r.to_dict() for r in res.runs]


def _same_run(a, b):
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.status == b.status and a.events == b.events and a.metrics == b.metrics


@pytest.fixture(scope="module")
def whole():
    """The campaign in one chunk per layout (the default chunk holds a layout's 2 x 2-3 robots)."""
    return run_campaigns([PAPER, STIFF], ROBOT, SPEC)


def test_chunks_cover_every_run_once_and_interleave_the_maps():
    chunks = campaign_chunks([PAPER, STIFF], ROBOT, SPEC, chunk=4)
    idx = np.concatenate([c.index for c in chunks])
    assert sorted(idx.tolist()) == list(range(SPEC.runs))
    assert all(c.robots <= 4 for c in chunks) and [c.number for c in chunks] == list(range(len(chunks)))
    assert chunks[0].map != chunks[1].map  # round-robin over the layouts: a stopped campaign has seen both maps
    # a chunk smaller than the gain-set count still holds one run (every gain set meets the same draws)
    assert all(len(c.index) == 1 for c in campaign_chunks([PAPER, STIFF], ROBOT, SPEC, chunk=1))


@pytest.mark.slow
@pytest.mark.parametrize("chunk", [1, 4])
def test_chunk_size_does_not_change_a_record_or_a_trace(whole, chunk):
    split = run_campaigns([PAPER, STIFF], ROBOT, SPEC, chunk=chunk)
    for a, b in zip(whole, split, strict=True):
        assert _records(a) == _records(b)
        assert any(r.fault is not None for r in a.runs)  # the faults are part of what must not move
        assert len(b.traces) > len(a.traces)  # it really was cut differently
        for r in a.runs:  # every recorded quantity of every robot, bit for bit
            _same_run(a.trace(r.index), b.trace(r.index))


@pytest.mark.slow
def test_parallel_kernels_of_a_large_chunk_change_nothing():
    """A chunk above the kernels' PARALLEL_MIN (numba prange) against chunks of 8 run on the serial kernels."""
    from corridornav.sim._kernels import PARALLEL_MIN

    spec = CampaignSpec(maps=("cluttered",), runs=PARALLEL_MIN + 6, seed=2, variants=1, duration=4.0, fault_share=0.3)
    big = run_campaigns([PAPER], ROBOT, spec, chunk=PARALLEL_MIN + 6)[0]
    small = run_campaigns([PAPER], ROBOT, spec, chunk=8)[0]
    assert len(big.traces) == 1 and len(small.traces) == 9
    assert _records(big) == _records(small)
    for i in (0, 33, PARALLEL_MIN + 5):
        _same_run(big.trace(i), small.trace(i))


@pytest.mark.slow
def test_a_trace_not_kept_is_simulated_again_bit_for_bit(whole):
    lean = run_campaigns([STIFF], ROBOT, SPEC, chunk=3, keep_traces=False)[0]
    assert lean.traces == () and _records(lean) == _records(whole[1])
    for r in (lean.runs[0], next(r for r in lean.runs if r.fault is not None)):
        _same_run(lean.trace(r.index), whole[1].trace(r.index))
    with pytest.raises(IndexError, match=r"CampaignResult\.trace: no run with index 99"):
        lean.trace(99)


@pytest.mark.parametrize("sonar", [SonarOptions(), SonarOptions(model="legacy")], ids=["physical", "legacy"])
@pytest.mark.parametrize("robot", ["pioneer-2dx", "ring24-generic"])
def test_every_random_quantity_depends_on_the_seed_alone(sonar, robot):
    """Sensor noise, dropouts, edge detection, wheel noise and slip, faults: a robot's whole run is the same in a
    batch of 5 and in batches of 2 and 3 in another order (the general sonar fit of the 24-ring included)."""
    prof = load_robot(robot)

    def factory(g, r, s):
        return Controller(g, r)

    seeds = [11, 3, 8, 5, 2]
    starts = np.array([[0.5, y, h] for y, h in zip((0.3, -0.2, 0.0, 0.1, -0.3), (0.0, 0.1, -0.15, 0.05, 0.0),
                                                    strict=True)])
    faults = [[], [SonarFault((0,), 1.0, 3.0)], [], [], [SonarFault((1, 2), 0.5)]]
    kw = {"controller": factory, "options": SimOptions(sonar=sonar), "duration": 5.0}
    whole = simulate_batch("paper-corridor", prof, PAPER, seeds=seeds, start_poses=starts, faults=faults, **kw)
    order = [4, 1, 0, 3, 2]
    a = simulate_batch("paper-corridor", prof, PAPER, seeds=[seeds[i] for i in order[:2]], start_poses=starts[order[:2]],
                       faults=[faults[i] for i in order[:2]], **kw)
    b = simulate_batch("paper-corridor", prof, PAPER, seeds=[seeds[i] for i in order[2:]], start_poses=starts[order[2:]],
                       faults=[faults[i] for i in order[2:]], **kw)
    for j, i in enumerate(order):
        _same_run(whole[i], (a[j] if j < 2 else b[j - 2]))
    assert not np.array_equal(whole[0].odometry, whole[1].odometry)  # the streams do differ between seeds


def _interrupt_at(n):
    """A progress callback that raises KeyboardInterrupt (as Ctrl-C would) on its ``n``-th call."""
    calls = []

    def progress(text):
        calls.append(text)
        if len(calls) == n:
            raise KeyboardInterrupt

    return progress


@pytest.mark.slow
def test_an_interrupt_keeps_the_completed_chunks(whole):
    progress = _interrupt_at(3)
    chunks = campaign_chunks([PAPER, STIFF], ROBOT, SPEC, chunk=4)
    with pytest.raises(CampaignInterrupted, match="campaign interrupted after") as info:
        # one after the other: the three completed chunks are the first three
        run_campaigns([PAPER, STIFF], ROBOT, SPEC, progress=progress, chunk=4, executor=InProcessExecutor(1))
    part = info.value.results
    done = sorted(np.concatenate([c.index for c in chunks[:3]]).tolist())
    assert len(part) == 2 and all(p.partial for p in part) and not whole[0].partial
    for p, w in zip(part, whole, strict=True):
        assert [r.index for r in p.runs] == done  # what ran, and only that
        assert _records(p) == [r.to_dict() for r in w.runs if r.index in done]
    claim = deployed_safety_claim(part[0], 0.01)
    assert claim.evidence["runs"] == len(done) < SPEC.runs and claim.evidence["partial"] is True
    assert part[0].summary()["partial"] is True and part[0].summary()["runs_planned"] == SPEC.runs


@pytest.mark.slow
def test_threads_equal_one_after_the_other_and_an_interrupt_keeps_what_completed(whole):
    """In-process chunks on 1, 2 or 3 threads: the same records and traces bit for bit; interrupted, the result holds
    exactly the chunks that came back (on threads, not necessarily the first ones), each run as in the whole."""
    one = run_campaigns([PAPER, STIFF], ROBOT, SPEC, chunk=3, executor=InProcessExecutor(1))
    for threads in (2, 3):
        many = run_campaigns([PAPER, STIFF], ROBOT, SPEC, chunk=3, executor=InProcessExecutor(threads))
        for a, b in zip(one, many, strict=True):
            assert _records(a) == _records(b)
            for r in a.runs:
                _same_run(a.trace(r.index), b.trace(r.index))
    progress = _interrupt_at(3)
    chunks = campaign_chunks([PAPER, STIFF], ROBOT, SPEC, chunk=3)
    with pytest.raises(CampaignInterrupted) as info:
        run_campaigns([PAPER, STIFF], ROBOT, SPEC, progress=progress, chunk=3, executor=InProcessExecutor(2))
    part = info.value.results
    got = {r.index for r in part[0].runs}
    came_back = [c for c in chunks if set(c.index.tolist()) <= got]
    assert len(came_back) == 3 and got == {int(i) for c in came_back for i in c.index}
    for p, w in zip(part, whole, strict=True):
        assert p.partial and _records(p) == [r.to_dict() for r in w.runs if r.index in got]


def test_threads_cancel_the_running_items_when_the_consumer_stops():
    """Closing the stream (what an interrupt does) stops the items still running at their next control period
    (BatchCancelled) and never starts the waiting ones."""
    from corridornav.sim.runner import BatchCancelled

    seen = []

    def item(duration):
        try:
            simulate_batch("paper-corridor-clear", ROBOT, PAPER, seeds=[1], duration=duration)
        except BatchCancelled:
            seen.append(("cancelled", duration))
            raise
        seen.append(("finished", duration))
        return duration

    # the short item comes back first; each long one would run 3,000 s of robot time
    stream = InProcessExecutor(2).run(item, [0.5, 3000.0, 3000.0, 3000.0])
    assert next(stream) == (0, 0.5)
    stream.close()  # waits for the running items: they stop within a period
    # item 1 was running; item 2 was submitted when item 0 came back (running, or cancelled before it started);
    # item 3 never was
    assert seen[0] == ("finished", 0.5) and ("cancelled", 3000.0) in seen
    assert set(seen[1:]) == {("cancelled", 3000.0)} and len(seen) <= 3


def test_an_item_that_fails_on_a_thread_raises_in_the_caller():
    def item(k):
        if k == 1:
            raise ValueError("item 1 failed")
        return k

    with pytest.raises(ValueError, match="item 1 failed"):
        list(InProcessExecutor(2).run(item, [0, 1, 2]))


def test_worker_threads_run_the_serial_kernels_and_restore_the_caller():
    import threading

    from corridornav.sim._kernels import PARALLEL_MIN, parallel_for, serial_kernels
    from corridornav.sim.runner import worker_thread

    assert parallel_for(PARALLEL_MIN) and not parallel_for(PARALLEL_MIN - 1)
    with worker_thread(threading.Event()):
        assert not parallel_for(10 * PARALLEL_MIN)
        with serial_kernels():
            pass
        assert not parallel_for(10 * PARALLEL_MIN)  # a nested block restores what it found
    assert parallel_for(PARALLEL_MIN)
    out = []
    with serial_kernels():  # thread-local: another thread still runs the multi-threaded kernels
        t = threading.Thread(target=lambda: out.append(parallel_for(PARALLEL_MIN)))
        t.start()
        t.join()
    assert out == [True]


@pytest.mark.parametrize("threads", [0, -1, 1.5, True, "2"])
def test_bad_thread_count_is_named(threads):
    with pytest.raises(ConfigError, match=r"InProcessExecutor.threads: expected a positive integer, got"):
        InProcessExecutor(threads)


def test_default_threads_is_this_process_cpus_at_most_4():
    from corridornav.verification.executor import default_threads

    assert 1 <= default_threads() <= 4 and InProcessExecutor().threads == default_threads()


def _wrapped_interrupt():
    """What a SIGINT inside numba's runtime (``_numba_unpickle``) raises: a SystemError chained to the interrupt."""
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("<function _numba_unpickle> returned a result with an exception set") from ki
    except SystemError as exc:
        return exc


@pytest.mark.slow
def test_an_interrupt_wrapped_by_numba_keeps_the_completed_chunks():
    """Ctrl-C landing in numba's runtime arrives as a SystemError whose cause is the KeyboardInterrupt: the campaign
    keeps what ran as for a plain interrupt; a SystemError of any other cause is not swallowed."""
    calls = []

    def progress(text, exc=None):
        calls.append(text)
        if len(calls) == 2:
            raise exc if exc is not None else _wrapped_interrupt()

    with pytest.raises(CampaignInterrupted, match="campaign interrupted after") as info:
        run_campaigns([PAPER], ROBOT, SPEC, progress=progress, chunk=4)
    assert info.value.results[0].partial and 0 < info.value.results[0].n_runs < SPEC.runs
    calls.clear()
    with pytest.raises(SystemError, match="something else"):
        run_campaigns([PAPER], ROBOT, SPEC, progress=lambda t: progress(t, SystemError("something else")), chunk=4)


def test_in_process_imports_no_dask():
    code = ("import sys; from corridornav import load_gains, load_robot; "
            "from corridornav.verification.campaign import CampaignSpec, run_campaigns; "
            "run_campaigns([load_gains('paper')], load_robot('pioneer-2dx'), CampaignSpec(maps=('paper-corridor-clear',), "
            "runs=2, variants=1, duration=1.0)); print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('dask', 'distributed')))")
    # outside the checkout: its corridornav/ directory would shadow a non-editable install (as in CI)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True,
                         cwd=tempfile.gettempdir())
    assert out.stdout.strip() == "[]"


def test_bad_chunk_and_executor_are_named():
    with pytest.raises(ConfigError, match=r"run_campaigns.chunk: expected a positive integer .*got 0"):
        run_campaigns([PAPER], ROBOT, SPEC, chunk=0)
    with pytest.raises(ConfigError, match=r"run_campaigns.executor: expected None, a scheduler address .*got int"):
        run_campaigns([PAPER], ROBOT, SPEC, executor=3)
    assert isinstance(executor_for(None), InProcessExecutor)


@pytest.mark.parametrize("address", ["127.0.0.1:8786", "tcp://host", "tcp://h:0", "tcp://h:99999", "http://h:1", 5])
def test_bad_scheduler_address(address):
    with pytest.raises(ConfigError, match=r"DaskExecutor.scheduler: expected a scheduler address tcp://HOST:PORT"):
        DaskExecutor(address)
    assert check_scheduler_address("tcp://[::1]:8786") == "tcp://[::1]:8786"


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_one_error():
    pytest.importorskip("distributed")
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ConfigError, match=rf"DaskExecutor.scheduler: no Dask scheduler answered at {address} within 1 s"):
        DaskExecutor(address, timeout=1.0)


def test_missing_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now raises ImportError
    with pytest.raises(MissingExtraError, match=r"corridornav\[distributed\]") as info:
        DaskExecutor("tcp://127.0.0.1:8786")
    assert isinstance(info.value, ImportError) and isinstance(info.value, ConfigError)


@pytest.fixture(scope="module")
def cluster_client():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster, distributed.Client(cluster) as client:
        yield client


CLEAR = CampaignSpec(maps=("paper-corridor-clear",), runs=20, seed=5, variants=1, duration=6.0, fault_share=0.3)


@pytest.mark.slow
def test_local_cluster_equals_in_process_bit_for_bit(cluster_client):
    local = run_campaigns([PAPER], ROBOT, CLEAR, chunk=4)[0]
    seen = []
    dask = run_campaigns([PAPER], ROBOT, CLEAR, chunk=4, executor=cluster_client, progress=seen.append)[0]
    assert _records(dask) == _records(local) and not dask.partial
    assert dask.traces == () and len(seen) == 5 and seen[-1].endswith("(5/5 chunks, 20/20 runs)")
    assert len(cluster_client.scheduler_info()["workers"]) == 2
    _same_run(dask.trace(7), local.trace(7))  # re-simulated here from the record, equal to the kept trace
    # by address too, with the traces shipped back on request
    address = cluster_client.scheduler.address
    shipped = run_campaigns([PAPER], ROBOT, CLEAR, chunk=7, executor=address, keep_traces=True)[0]
    assert _records(shipped) == _records(local) and len(shipped.traces) == 3
    _same_run(shipped.trace(19), local.trace(19))


@pytest.mark.slow
def test_local_cluster_interrupt_keeps_what_is_done(cluster_client):
    def stop(_text):
        raise KeyboardInterrupt

    with pytest.raises(CampaignInterrupted) as info:
        run_campaigns([PAPER], ROBOT, CLEAR, chunk=4, executor=cluster_client, progress=stop)
    part = info.value.results[0]
    local = run_campaigns([PAPER], ROBOT, CLEAR, chunk=4)[0]
    assert part.partial and part.n_runs == 4  # the one chunk that came back first
    assert _records(part) == [r.to_dict() for r in local.runs if r.index in {x.index for x in part.runs}]


@pytest.mark.slow
def test_worker_processes_equal_in_process_and_stop_at_the_same_chunk():
    from corridornav.verification.executor import ProcessExecutor

    local = run_campaigns([PAPER], ROBOT, CLEAR, chunk=4)[0]
    with ProcessExecutor(2) as ex:
        procs = run_campaigns([PAPER], ROBOT, CLEAR, chunk=4, executor=ex)[0]
        assert _records(procs) == _records(local) and not procs.partial

        # a stop decided on the first j chunks whatever order the workers finish them in
        def stop(records):
            return len(records) >= 8

        part_p = run_campaigns([PAPER], ROBOT, CLEAR, chunk=4, executor=ex, stop=stop)[0]
    part_l = run_campaigns([PAPER], ROBOT, CLEAR, chunk=4, stop=stop)[0]
    assert part_p.partial and part_l.partial and _records(part_p) == _records(part_l) and part_l.n_runs == 8


def test_worker_processes_bad_input():
    from corridornav.verification.design_job import campaign_workers
    from corridornav.verification.executor import ProcessExecutor

    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ConfigError, match=r"ProcessExecutor\.workers: expected a positive integer, got "):
            ProcessExecutor(bad)
        with pytest.raises(ConfigError, match=r"design --workers: expected a positive integer, got "):
            campaign_workers(300, bad)
    assert campaign_workers(8, None) == 1 and campaign_workers(300, 3) == 3


def test_process_workers_exit_when_their_parent_is_killed(tmp_path):
    """A killed parent leaves no pool workers behind (they were left running before)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "parent.py"
    script.write_text(
        "import os, sys, time\n"
        "from corridornav.verification.executor import ProcessExecutor\n"
        "def pid(_):\n    return os.getpid()\n"
        "if __name__ == '__main__':\n"
        "    ex = ProcessExecutor(2)\n"
        "    pids = sorted(v for _, v in ex.run(pid, [0, 1, 2, 3]))\n"
        "    print(' '.join(map(str, set(pids))), flush=True)\n"
        "    time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    workers = [int(v) for v in p.stdout.readline().split()]
    assert workers
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)

    def alive(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        # a zombie (exited, not yet reaped by its new parent) counts as gone
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().split(")")[-1].split()[0] != "Z"
        except OSError:
            return False

    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(alive(w) for w in workers):
        time.sleep(0.2)
    assert not any(alive(w) for w in workers)
