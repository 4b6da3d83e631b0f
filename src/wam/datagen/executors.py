"""Where episodes run: in this process, in a pool of local processes, or as tasks on a Dask cluster.

Every executor maps a picklable function over a list of independent tasks and yields the results as
they finish (in any order); the caller's single writer puts them back in episode order. A task
carries everything it needs (its episode's seed included), so a task retried elsewhere after a
worker dies returns exactly the same result.

Tasks report progress within themselves (a scoop done) with :func:`tick`: in this process and in
local worker processes it advances a shared counter that :attr:`Executor.ticks` reads; on a Dask
cluster it does nothing and progress advances per finished task.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from wam.errors import InputError

__all__ = ["Executor", "open_executor", "parse_scheduler", "tick"]

_ticks = None  # this process's shared progress counter (a multiprocessing Value), if any


def tick(n: int = 1) -> None:
    """Report ``n`` units of progress from inside a task (a no-op where nobody counts)."""
    if _ticks is not None:
        with _ticks.get_lock():
            _ticks.value += n


def _count_into(counter) -> None:
    global _ticks
    _ticks = counter


@dataclass
class Executor:
    """``map(fn, tasks)`` yields ``fn(task)`` for every task, in completion order; ``counter`` is the
    shared value the tasks' :func:`tick` calls advance (None on a Dask cluster)."""

    map: Callable[[Callable[[Any], Any], Iterable[Any]], Iterator[Any]]
    counter: Any = None

    @property
    def ticks(self) -> int | None:
        """Progress units reported by the tasks so far (None: not counted, see :func:`tick`)."""
        return None if self.counter is None else int(self.counter.value)


def parse_scheduler(text: str) -> tuple[str, int | None]:
    """``"local"`` / ``"local:N"`` -> ("local", N or None); anything else is a scheduler address."""
    text = str(text).strip()
    if text == "local":
        return "local", None
    if text.startswith("local:"):
        n = text.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise InputError(f"--scheduler {text!r}: expected local:N with N >= 1 worker processes")
        return "local", int(n)
    if not text:
        raise InputError("--scheduler: expected a scheduler address (tcp://host:8786) or local[:N]")
    return text, None


@contextmanager
def open_executor(*, workers: int = 1, scheduler: str | None = None,
                  log: Callable[[str], None] | None = print) -> Iterator[Executor]:
    """The executor of ``workers`` local processes, or of the Dask ``scheduler`` when given.

    Args:
        workers: Local processes (1: run in this process). Ignored with ``scheduler``.
        scheduler: A Dask scheduler address, or ``local[:N]`` for a local cluster of N worker
            processes (default: one per core).
        log: Receives the Dask dashboard address (None: silent).
    """
    if scheduler:
        with _dask(scheduler, log) as run:
            yield Executor(run)
        return
    ctx = mp.get_context("spawn" if sys.platform == "darwin" else "fork")
    counter = ctx.Value("q", 0)
    if workers <= 1:
        _count_into(counter)
        try:
            yield Executor(_serial, counter)
        finally:
            _count_into(None)
    else:
        with ctx.Pool(processes=int(workers), initializer=_count_into, initargs=(counter,)) as pool:
            yield Executor(lambda fn, tasks: pool.imap_unordered(fn, list(tasks), chunksize=1), counter)


def _serial(fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
    for task in tasks:
        yield fn(task)


@contextmanager
def _dask(scheduler: str, log: Callable[[str], None] | None) -> Iterator[Callable[..., Iterator[Any]]]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError("--scheduler needs Dask: pip install 'wam[distributed]'") from None
    address, n = parse_scheduler(scheduler)
    cluster = None
    if address == "local":
        # One thread per worker process: episodes are pure-Python CPU work that holds the GIL.
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout="30s")
        except OSError as err:
            raise InputError(f"--scheduler {address}: cannot reach the Dask scheduler ({err})") from None
    if log is not None:
        log(f"dask: {len(client.scheduler_info()['workers'])} workers, dashboard {client.dashboard_link}")

    def run(fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        # pure=False: every task is submitted even if two look alike; a worker lost mid-task has its
        # tasks rescheduled by the scheduler, and the result is the same since the task holds its seed.
        futures = client.map(fn, list(tasks), pure=False)
        for future in as_completed(futures):
            result = future.result()
            future.release()
            yield result

    try:
        yield run
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
