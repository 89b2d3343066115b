"""Where a campaign's chunks run: in this process (the default) or on a Dask cluster.

An executor takes a picklable function and a list of work items and yields ``(position, result)`` pairs,
position being the item's index in the list, **as the items complete** (in any order). Whoever merges the
results (:func:`corridornav.verification.campaign.run_campaigns`) orders them by position and by the runs'
indices, so the merged result does not depend on the executor, on the completion order or on how the work
was cut (each run's outcome depends on its own seed only, see :func:`corridornav.sim.simulate_batch`).

* :class:`InProcessExecutor`: runs the items in this process, on a few threads of it at once (the simulator's kernels
  release the interpreter) or one after the other; nothing beyond the standard library.
* :class:`ProcessExecutor`: worker processes of this machine (``concurrent.futures``, e.g. both cores of a
  2-core machine); nothing beyond the standard library.
* :class:`DaskExecutor`: submits every item to a Dask cluster (``dask.distributed``, the optional extra
  ``corridornav[distributed]``), from a scheduler address ``tcp://HOST:PORT`` or a
  :class:`distributed.Client` the caller made (e.g. on a :class:`distributed.LocalCluster`); results stream back
  through :func:`distributed.as_completed`. The workers need corridornav (same version) installed: items and
  results travel with Dask's own serialisation (pickle over the wire; nothing is written to disk).

When the consumer stops iterating (an interrupt, an exception in a progress callback), the Dask executor
cancels the items that have not finished; what already came back stays with the consumer.

References
----------
Dask Development Team, "Dask: Library for dynamic task scheduling" (2016), https://dask.org;
``distributed`` documentation, "Futures" (``Client.submit``, ``as_completed``).
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol

from corridornav.analysis._io import ConfigError

__all__ = ["DaskExecutor", "Executor", "InProcessExecutor", "MissingExtraError", "ProcessExecutor", "default_threads",
           "executor_for"]

#: ``tcp://HOST:PORT`` (or ``tls://``): a Dask scheduler address as ``dask scheduler`` prints it.
_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


class MissingExtraError(ImportError, ConfigError):
    """An optional dependency is not installed; the message names the extra that brings it."""


class Executor(Protocol):
    """What :func:`corridornav.verification.campaign.run_campaigns` needs of an executor."""

    name: str

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Yield ``(position, fn(items[position]))`` for every item, as each completes."""
        ...


class InProcessExecutor:
    """Every item in this process: on ``threads`` threads of it at once, or one after the other.

    With more than one thread and more than one item, each item runs on a thread of a pool of ``threads``
    (:func:`corridornav.sim.runner.worker_thread`): the simulator's kernels are compiled ``nogil`` and run
    single-threaded there, so one thread's kernels overlap another's numpy glue, which holds the interpreter. Results
    come back as the items complete; at most ``threads`` run at once. When the consumer stops iterating (an
    interrupt, an exception), the running items stop within one control period (they raise
    :class:`~corridornav.sim.runner.BatchCancelled`, dropped) and the waiting ones never start. With one thread (or
    one item) the items run in list order in the calling thread, with numba's multi-threaded kernels for large
    batches. Either way the results are the same: a run depends on its own seed only.

    Parameters
    ----------
    threads : int, optional
        Threads (at least 1). Default :func:`default_threads`: the CPUs this process may use, at most 4.

    Raises
    ------
    ConfigError
        ``threads`` is not a positive integer.
    """

    name = "in-process"

    def __init__(self, threads: int | None = None) -> None:
        if threads is None:
            threads = default_threads()
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ConfigError(f"InProcessExecutor.threads: expected a positive integer, got {threads!r}")
        self.threads = threads

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Yield ``(position, fn(item))``: as items complete on the threads, or in order with one thread."""
        if self.threads == 1 or len(items) < 2:
            for k, item in enumerate(items):
                yield k, fn(item)
            return
        import concurrent.futures as cf

        from corridornav.sim.runner import worker_thread

        cancel = threading.Event()

        def call(item: Any) -> Any:
            with worker_thread(cancel):
                return fn(item)

        pool = cf.ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="corridornav-chunk")
        try:
            # on an early stop the running items end at their next period; their results (or BatchCancelled) drop
            yield from _bounded(lambda item: pool.submit(call, item), items, self.threads, on_stop=cancel.set)
        finally:
            pool.shutdown(wait=True)


def _bounded(submit: Callable[[Any], Any], items: Sequence[Any], in_flight: int,
             on_stop: Callable[[], Any] | None = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(position, result)`` of ``concurrent.futures`` futures as they complete, ``in_flight`` at most.

    ``submit(item)`` returns a future; the next item is submitted as one completes, so a consumer that stops
    iterating leaves at most ``in_flight`` items running. On the way out (done, an error, or the consumer gone)
    ``on_stop`` is called and the futures not yet started are cancelled.
    """
    import concurrent.futures as cf

    todo = iter(enumerate(items))
    running: dict[Any, int] = {}

    def submit_next() -> None:
        nxt = next(todo, None)
        if nxt is not None:
            running[submit(nxt[1])] = nxt[0]

    for _ in range(in_flight):
        submit_next()
    try:
        while running:
            done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: running[f]):
                k = running.pop(fut)
                submit_next()
                yield k, fut.result()
    finally:
        if on_stop is not None:
            on_stop()
        for fut in running:
            fut.cancel()


def default_threads() -> int:
    """The CPUs this process may use (its affinity mask where the OS has one), at most 4 (measured:
    ``benchmarks/bench_campaign_scale.py``)."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on every OS
        n = os.cpu_count() or 1
    return max(1, min(n, 4))


def check_scheduler_address(address: Any, where: str = "DaskExecutor.scheduler") -> str:
    """``address`` if it reads ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` with a port in 1..65535.

    Examples
    --------
    >>> check_scheduler_address("tcp://127.0.0.1:8786")
    'tcp://127.0.0.1:8786'
    """
    m = _ADDRESS.match(address) if isinstance(address, str) else None
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ConfigError(f"{where}: expected a scheduler address tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786), "
                          f"got {address!r}")
    return str(address)


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise MissingExtraError("DaskExecutor: needs dask.distributed, which is not installed; install the extra "
                                "with pip install 'corridornav[distributed]'") from None
    return distributed


def _exit_with_parent(parent: int, period: float = 1.0) -> None:
    """Worker initializer: a daemon thread ends the worker once its parent process is gone.

    A pool's workers wait for work on a pipe; when the parent is killed (``SIGKILL``, ``SIGTERM`` without cleanup)
    nothing tells them, and they were left running (measured: two idle workers 17 minutes after their ``design``
    was killed). Polling ``os.getppid()`` (re-parented once the parent dies) costs nothing measurable.
    """

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, name="corridornav-parent-watch", daemon=True).start()


class ProcessExecutor:
    """Items on a pool of worker processes of this machine (``concurrent.futures``, start method ``spawn``).

    Each worker imports corridornav once and loads the compiled kernels from numba's on-disk cache; items and
    results are pickled. At most ``workers`` items run at once, submitted as workers free up, so a consumer that
    stops iterating leaves at most ``workers`` items running (waited for, their results dropped). As with any
    ``spawn`` pool, a script that uses it must guard its entry point (``if __name__ == "__main__":``); the
    ``corridornav`` command and ``python -m`` entry points are guarded.

    Parameters
    ----------
    workers : int
        Worker processes (at least 1).

    Raises
    ------
    ConfigError
        ``workers`` is not a positive integer.
    """

    name = "processes"

    def __init__(self, workers: int) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"ProcessExecutor.workers: expected a positive integer, got {workers!r}")
        self.workers = workers
        self._pool: Any = None

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Yield ``(position, fn(item))`` as items complete, keeping ``workers`` of them in flight."""
        import concurrent.futures as cf
        import multiprocessing as mp

        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                                initializer=_exit_with_parent, initargs=(os.getpid(),))
        pool = self._pool
        yield from _bounded(lambda item: pool.submit(fn, item), items, self.workers)

    def close(self) -> None:
        """Shut the worker processes down."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> ProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DaskExecutor:
    """Items as Dask futures on a cluster; results as they complete.

    Parameters
    ----------
    scheduler : str or distributed.Client
        A scheduler address ``tcp://HOST:PORT`` (the executor connects and owns the client: close it with
        :meth:`close` or use the executor as a context manager) or a client the caller owns.
    timeout : float, s
        How long to wait for the scheduler to answer when connecting to an address.
    where : str
        How error messages name the address (``corridornav campaign`` says ``campaign --scheduler``).

    Raises
    ------
    ConfigError
        A malformed address (naming ``DaskExecutor.scheduler``), a scheduler that does not answer within
        ``timeout``.
    MissingExtraError
        ``dask.distributed`` is not installed (the extra ``corridornav[distributed]``).
    """

    name = "dask"

    def __init__(self, scheduler: Any, *, timeout: float = 10.0, where: str = "DaskExecutor.scheduler") -> None:
        dist = _distributed()
        if isinstance(scheduler, dist.Client):
            self.client, self._owned = scheduler, False
        else:
            address = check_scheduler_address(scheduler, where)
            try:
                self.client, self._owned = dist.Client(address, timeout=timeout, set_as_default=False), True
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"{where}: no Dask scheduler answered at {address} within "
                                  f"{timeout:g} s ({type(exc).__name__}); start one with 'dask scheduler' and "
                                  f"'dask worker {address}', or leave --scheduler out to run in-process") from None
        self.address = str(self.client.scheduler.address) if self.client.scheduler is not None else "?"

    def workers(self) -> int:
        """Workers connected to the scheduler now."""
        return len(self.client.scheduler_info().get("workers", {}))

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Submit every item, yield ``(position, result)`` as each completes; cancel the rest when stopped early."""
        dist = _distributed()
        futures = [self.client.submit(fn, item, pure=False, priority=-k) for k, item in enumerate(items)]
        position = {f.key: k for k, f in enumerate(futures)}
        pending = set(position)
        try:
            for fut in dist.as_completed(futures):
                k = position[fut.key]
                result = fut.result()
                pending.discard(fut.key)
                yield k, result
        finally:
            left = [f for f in futures if f.key in pending]
            if left:
                self.client.cancel(left)

    def close(self) -> None:
        """Close the client if this executor opened it (a caller's client is left open)."""
        if self._owned:
            self.client.close()

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def executor_for(executor: Any) -> Any:
    """The executor ``run_campaigns(executor=...)`` means: ``None`` in-process, an address or a
    ``distributed.Client`` a :class:`DaskExecutor`, an object with ``run(fn, items)`` itself.

    Raises
    ------
    ConfigError
        Anything else (naming ``run_campaigns.executor``).
    """
    if executor is None:
        return InProcessExecutor()
    if isinstance(executor, str):
        return DaskExecutor(executor)
    if type(executor).__module__.split(".")[0] == "distributed":  # a Client (it has a run() of its own)
        return DaskExecutor(executor)
    if callable(getattr(executor, "run", None)) and isinstance(getattr(executor, "name", None), str):
        return executor
    raise ConfigError(f"run_campaigns.executor: expected None, a scheduler address tcp://HOST:PORT, a "
                      f"distributed.Client or an executor with run(fn, items), got {type(executor).__name__}")
