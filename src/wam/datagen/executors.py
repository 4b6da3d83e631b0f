"""Where episodes run: in this process, in a pool of local processes, or as tasks on a Dask cluster.

Every executor maps a picklable function over a list of independent tasks and yields the results as
they finish (in any order); the caller's single writer puts them back in episode order. A task
carries everything it needs (its episode's seed included), so a task retried elsewhere after a
worker dies returns exactly the same result.

On a Dask cluster only a bounded window of tasks is in flight at a time (by default two per worker
thread the cluster has, looked up as tasks finish, so workers that join later get work); the rest wait
on the client, so a run of a million episodes does not put a million tasks on the scheduler.

A task that needs a GPU (the batches of piles of the particle domains on a CUDA device) is submitted
with Dask resources (:func:`device_resources`: ``{"GPU": 1}``), so the scheduler runs it only on a
worker that declares one (``dask worker ADDRESS --nthreads 1 --resources GPU=1``) and never two on
one GPU slot at a time.

Tasks report progress within themselves (a scoop done) with :func:`tick`: in this process and in
local worker processes it advances a shared counter that :attr:`Executor.ticks` reads; on a Dask
cluster it does nothing and progress advances per finished task.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from wam.errors import InputError

__all__ = ["Executor", "device_resources", "open_executor", "parse_scheduler", "tick"]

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


def device_resources(device: str) -> dict[str, float] | None:
    """The Dask resources a task simulating on Warp ``device`` needs: one GPU on CUDA, none on the CPU."""
    return {"GPU": 1} if str(device).startswith("cuda") else None


@contextmanager
def open_executor(*, workers: int = 1, scheduler: str | None = None, max_in_flight: int | None = None,
                  resources: Mapping[str, float] | None = None,
                  log: Callable[[str], None] | None = print) -> Iterator[Executor]:
    """The executor of ``workers`` local processes, or of the Dask ``scheduler`` when given.

    Args:
        workers: Local processes (1: run in this process). Ignored with ``scheduler``.
        scheduler: A Dask scheduler address, or ``local[:N]`` for a local cluster of N worker
            processes (default: one per core).
        max_in_flight: Tasks on the Dask cluster at a time at most (default: two per worker thread,
            at least two). Ignored without ``scheduler``.
        resources: Dask resources every task needs (``{"GPU": 1}``, see :func:`device_resources`);
            the workers of ``local[:N]`` declare them, those of a running cluster must (else an
            :class:`~wam.errors.InputError`). Ignored without ``scheduler``.
        log: Receives the Dask dashboard address (None: silent).
    """
    if scheduler:
        if max_in_flight is not None and int(max_in_flight) < 1:
            raise InputError(f"max_in_flight must be >= 1, got {max_in_flight}")
        with _dask(scheduler, max_in_flight, dict(resources or {}), log) as run:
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
def _dask(scheduler: str, max_in_flight: int | None, resources: dict[str, float],
          log: Callable[[str], None] | None) -> Iterator[Callable[..., Iterator[Any]]]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError("--scheduler needs Dask: pip install 'wam[distributed]'") from None
    address, n = parse_scheduler(scheduler)
    cluster = None
    if address == "local":
        # One thread per worker process: episodes are pure-Python CPU work that holds the GIL.
        # With resources every local worker declares them: local:N on a CUDA device runs N batches
        # side by side on that GPU.
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               resources=resources or None)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout="30s")
        except OSError as err:
            raise InputError(f"--scheduler {address}: cannot reach the Dask scheduler ({err})") from None
    workers = client.scheduler_info()["workers"]
    if resources and not any(all(w.get("resources", {}).get(k, 0) >= v for k, v in resources.items())
                             for w in workers.values()):
        client.close()
        if cluster is not None:
            cluster.close()
        need = " ".join(f"{k}={v:g}" for k, v in resources.items())
        raise InputError(f"--scheduler {address}: no worker declares the resources {need} these tasks need "
                         f"(start such workers with `dask worker {address} --nthreads 1 --resources "
                         f"{need}`)")
    if log is not None:
        log(f"dask: {len(workers)} workers, dashboard {client.dashboard_link}")

    def window() -> int:
        if max_in_flight is not None:
            return int(max_in_flight)
        return max(2, 2 * sum(client.nthreads().values()))

    def run(fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        # pure=False: every task is submitted even if two look alike; a worker lost mid-task has its
        # tasks rescheduled by the scheduler, and the result is the same since the task holds its seed.
        waiting = iter(tasks)
        running = as_completed()
        in_flight = 0

        def refill() -> None:
            nonlocal in_flight
            for task in itertools.islice(waiting, max(0, window() - in_flight)):
                running.add(client.submit(fn, task, pure=False, resources=resources or None))
                in_flight += 1

        refill()
        for future in running:  # futures added while iterating are waited for too
            result = future.result()
            future.release()
            in_flight -= 1
            refill()
            yield result

    try:
        yield run
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
