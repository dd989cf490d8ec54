"""Where the runs of a campaign execute: Dask (a local cluster, or ``--scheduler``) or, when
Dask is not installed, a pool of local worker processes (``concurrent.futures``).

Both yield each run exactly once, as ``(index, record)``, whatever happens to the workers:

* Dask retries a task whose worker died (the scheduler's ``allowed-failures``, 3 by default)
  and then raises ``KilledWorker``: the run is recorded as ``error`` with that reason. Dask
  counts a death against every task the worker held, queued ones too, so on the local cluster
  no more runs are submitted than there are worker threads: normally a run that kills its
  worker does not use up its neighbours' retries (while a killed worker restarts, the other
  may be given two).
* The process pool breaks as a whole when a worker process dies (``BrokenProcessPool``): the
  runs in flight are put aside, the pool is rebuilt, and each suspect is run again ALONE, so a
  run that kills its worker every time is recorded as ``error`` after :data:`MAX_ATTEMPTS`
  tries while its neighbours are not blamed.

A lost Dask cluster (scheduler gone) ends the campaign with a :class:`SweepError` saying that
the finished runs are kept; the journal makes the next invocation continue.
"""
from __future__ import annotations

import collections
import contextlib
import logging
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from vsgen.studies.sweep_spec import SweepError

__all__ = ["Runner", "DaskRunner", "ProcessRunner", "open_runner", "have_dask", "check_scheduler",
           "MAX_ATTEMPTS", "SWEEP_EXTRA"]

MAX_ATTEMPTS = 3
SWEEP_EXTRA = "vsgen[sweep]"
Task = dict[str, Any]
Record = dict[str, Any]
Failed = Callable[[int, str], Record]


def have_dask() -> bool:
    """True when ``dask.distributed`` imports."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


class Runner:
    """Runs tasks and yields ``(index, record)`` once per index, in completion order."""

    name = "runner"
    workers = 0

    def results(self, tasks: Sequence[tuple[int, Task]], fn: Callable[[Task], Record],
                failed: Failed) -> Iterator[tuple[int, Record]]:
        raise NotImplementedError


class DaskRunner(Runner):
    """Tasks on a Dask client (a fresh process LocalCluster or an existing scheduler).

    ``window``: at most that many runs submitted at once (the local cluster: its worker
    threads, so that a worker holds only the run it executes); None submits every run and
    leaves the placement to the scheduler (``--scheduler``, which may scale with the queue)."""

    def __init__(self, client: Any, name: str, window: int | None = None) -> None:
        self.client, self.name, self.window = client, name, window
        self.workers = len(client.scheduler_info().get("workers", {}))

    def results(self, tasks: Sequence[tuple[int, Task]], fn: Callable[[Task], Record],
                failed: Failed) -> Iterator[tuple[int, Record]]:
        from distributed import as_completed
        queue = collections.deque(tasks)
        index: dict[str, int] = {}
        pending: dict[str, Any] = {}
        done = as_completed()

        def submit() -> None:
            i, task = queue.popleft()
            fut = self.client.submit(fn, task, pure=False)
            index[fut.key], pending[fut.key] = i, fut
            done.add(fut)

        for _ in range(min(len(queue), self.window or len(queue))):
            submit()
        try:
            for fut in done:
                i = index.pop(fut.key)
                try:
                    rec = fut.result()
                except (CancelledError, OSError) as e:  # the cluster, not the run, failed
                    raise SweepError("--scheduler", f"lost the Dask cluster ({type(e).__name__}: "
                                     f"{e}); finished runs are kept: run the same command again "
                                     "to continue") from None
                except Exception as e:  # e.g. KilledWorker: the run's own failure
                    rec = failed(i, f"{type(e).__name__}: {e}")
                pending.pop(fut.key).release()   # dropped once taken: never recomputed
                if queue:
                    submit()
                yield i, rec
        finally:
            self.client.cancel(list(pending.values()))


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    terminate = getattr(pool, "terminate_workers", None)          # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            proc.terminate()


def _ignore_sigint() -> None:
    """Worker processes leave Ctrl-C to the campaign, which cancels them."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessRunner(Runner):
    """Tasks on local worker processes; survives a worker that dies (see the module doc)."""

    def __init__(self, workers: int, context: str = "spawn") -> None:
        self.workers, self.name = workers, "processes"
        self._ctx = multiprocessing.get_context(context)
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        self.close()
        self._pool = ProcessPoolExecutor(self.workers, mp_context=self._ctx,
                                         initializer=_ignore_sigint)
        return self._pool

    def close(self, kill: bool = False) -> None:
        """Shut the pool down; ``kill`` (an interruption): without waiting for the runs in
        flight, whose workers ignore Ctrl-C and never see a SIGTERM sent to the campaign."""
        if self._pool is not None:
            if kill:
                _terminate_workers(self._pool)
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def results(self, tasks: Sequence[tuple[int, Task]], fn: Callable[[Task], Record],
                failed: Failed) -> Iterator[tuple[int, Record]]:
        by_index = dict(tasks)
        fresh = collections.deque(i for i, _ in tasks)
        suspects: collections.deque[int] = collections.deque()
        attempts: collections.Counter[int] = collections.Counter()
        inflight: dict[Future[Record], int] = {}
        pool = self._new_pool()
        while fresh or suspects or inflight:
            broken = self._fill(pool, fn, by_index, fresh, suspects, inflight)
            if not broken:
                wait(list(inflight), return_when=FIRST_COMPLETED)
            for fut in [f for f in inflight if f.done()]:
                exc = fut.exception()
                if isinstance(exc, BrokenProcessPool):
                    broken = True
                    continue
                i = inflight.pop(fut)
                yield i, (fut.result() if exc is None else failed(i, f"{type(exc).__name__}: {exc}"))
            if broken:  # every run still in flight died with the pool: suspects, run alone
                for i in sorted(inflight.values()):
                    attempts[i] += 1
                    if attempts[i] >= MAX_ATTEMPTS:
                        yield i, failed(i, f"a worker process died {attempts[i]} times while "
                                           "running it (BrokenProcessPool: killed, out of "
                                           "memory or crashed)")
                    else:
                        suspects.append(i)
                inflight.clear()
                pool = self._new_pool()
        self.close()

    def _fill(self, pool: ProcessPoolExecutor, fn: Callable[[Task], Record],
              by_index: dict[int, Task], fresh: collections.deque[int],
              suspects: collections.deque[int], inflight: dict[Future[Record], int]) -> bool:
        """Submit up to the window (one at a time while suspects remain); True if broken."""
        source, window = (suspects, 1) if suspects else (fresh, self.workers)
        while source and len(inflight) < window:
            i = source.popleft()
            try:
                inflight[pool.submit(fn, by_index[i])] = i
            except BrokenProcessPool:
                source.appendleft(i)
                return True
        return False


def _dask_client(scheduler: str | None, workers: int, timeout: float) -> Any:
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout=timeout), None
        except (OSError, TimeoutError, ValueError) as e:
            raise SweepError("--scheduler", f"cannot reach the Dask scheduler {scheduler!r} "
                                            f"within {timeout:g} s: {e}") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0", host="127.0.0.1", silence_logs=logging.ERROR)
    return Client(cluster), cluster


def check_scheduler(scheduler: str | None, use_dask: bool | None = None) -> bool:
    """Whether Dask will be used; a :class:`SweepError` if ``scheduler`` is given without it."""
    dask = have_dask() if use_dask is None else use_dask
    if scheduler and not dask:
        raise SweepError("--scheduler", "a Dask scheduler needs dask.distributed, which is not "
                                        f"installed: pip install '{SWEEP_EXTRA}' (without "
                                        "--scheduler, runs go to local worker processes)")
    return dask


@contextlib.contextmanager
def open_runner(scheduler: str | None = None, workers: int | None = None,
                timeout: float = 5.0, use_dask: bool | None = None) -> Iterator[Runner]:
    """The runner for a campaign.

    ``scheduler`` needs Dask (a :class:`SweepError` naming the ``sweep`` extra otherwise).
    Without it: a local Dask cluster when Dask is installed, else worker processes;
    ``workers`` defaults to the number of cores. ``use_dask=False`` forces processes."""
    dask = check_scheduler(scheduler, use_dask)
    n = workers or os.cpu_count() or 1
    if not dask:
        runner = ProcessRunner(n)
        try:
            yield runner
        except BaseException:
            runner.close(kill=True)
            raise
        finally:
            runner.close()
        return
    client, cluster = _dask_client(scheduler, n, timeout)
    try:
        # the local cluster has one thread a worker: one run in flight per worker
        yield DaskRunner(client, scheduler or "local", None if scheduler else n)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
