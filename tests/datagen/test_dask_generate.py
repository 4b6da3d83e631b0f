"""`wam generate minslope --scheduler`: episodes as Dask tasks give the same store as local workers."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from wam.datagen.executors import open_executor, parse_scheduler
from wam.datagen.minslope.generate import GenerateConfig, generate
from wam.errors import InputError
from wam.schemas.store import SampleStore

pytest.importorskip("distributed")

ARRAYS = ("height", "delta_h", "sweep", "dig_depth", "volume", "action", "episode", "step", "split",
          "roi_pose")
CONFIG = GenerateConfig(episodes=4, seed=11, roi="roi10", max_scoops=10)


def _arrays(path):
    store = SampleStore.open(path)
    return {name: store.read(name) for name in ARRAYS}


def _same(a, b):
    for name in ARRAYS:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


@pytest.fixture(scope="module")
def pool_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("dask") / "k2"
    generate(out, CONFIG, workers=2, progress=False)
    return out


def test_a_local_cluster_of_two_processes_writes_the_same_store(pool_store, tmp_path, capsys):
    out = tmp_path / "dask"
    # A window of 2 of the 4 episodes: the later two are submitted as the first ones finish.
    summary = generate(out, CONFIG, scheduler="local:2", max_in_flight=2, progress=None)
    assert summary["simulated_episodes"] == CONFIG.episodes
    _same(_arrays(pool_store), _arrays(out))
    assert SampleStore.open(out).provenance == SampleStore.open(pool_store).provenance
    assert "dashboard http" in capsys.readouterr().out


def test_at_most_max_in_flight_tasks_reach_the_scheduler():
    from distributed import default_client

    def tasks_on_scheduler():
        return default_client().run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks))

    seen = []
    with open_executor(scheduler="local:2", max_in_flight=2, log=None) as executor:
        for _ in executor.map(time.sleep, [0.2] * 6):
            seen.append(tasks_on_scheduler())
    assert len(seen) == 6
    # Unbounded, the scheduler would hold the five unfinished tasks after the first result; a release
    # or a submission may reach it a moment late, so it may hold fewer than two, never more.
    assert 1 <= max(seen) <= 2, seen


def test_scheduler_names_are_checked():
    assert parse_scheduler("local") == ("local", None)
    assert parse_scheduler("local:3") == ("local", 3)
    assert parse_scheduler("tcp://10.0.0.2:8786") == ("tcp://10.0.0.2:8786", None)
    with pytest.raises(InputError, match="local:N"):
        parse_scheduler("local:zero")
    with pytest.raises(InputError, match="max_in_flight"), open_executor(scheduler="local", max_in_flight=0):
        pass


def test_a_worker_killed_mid_run_leaves_the_store_identical(tmp_path):
    from distributed import default_client

    # Episodes long enough (about a second each) that a worker is caught in the middle of one.
    config = GenerateConfig(episodes=3, seed=11, roi="roi10", max_scoops=40)
    generate(tmp_path / "pool", config, workers=2, progress=False)

    killed = []

    def kill_one_worker():
        # Wait for the run's client, then kill a worker process while it simulates an episode: the
        # nanny starts a new one and the scheduler reruns the lost task, whose seed it carries.
        for _ in range(1200):
            try:
                client = default_client()
            except ValueError:
                client = None
            busy = [w for w, tasks in client.processing().items() if tasks] if client is not None else []
            if busy:
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.02)

    thread = threading.Thread(target=kill_one_worker, daemon=True)
    thread.start()
    generate(tmp_path / "killed", config, scheduler="local:2", progress=False)
    thread.join(timeout=5)
    assert killed, "no worker was killed"
    _same(_arrays(tmp_path / "pool"), _arrays(tmp_path / "killed"))
