"""A writer killed by SIGKILL mid-episode leaves a valid store; resuming gives the uninterrupted bytes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from wam.schemas.atomic_store import LOCK_NAME
from wam.schemas.sample import ARRAYS
from wam.schemas.store import SampleStore
from wam.schemas.synthetic import write_synthetic_store
from wam.schemas.validate import validate_store

CFG = dict(n_episodes=12, n=6, roi_cells=24)  # 72 samples: chunk 512 at R=24, every append rewrites chunk 0

# Writes the store; with WAM_KILL="j,k" the process SIGKILLs itself on the k-th file write after the
# j-th commit (root zarr.json write; j = 0 counts from the start), half-way through writing the
# temporary file: a real kill -9 at a known point, the same in every run.
CHILD = """
import os, signal, sys
from pathlib import Path
import wam.schemas.atomic_store as atomic, wam.schemas.store.layout as store
from wam.schemas.synthetic import write_synthetic_store
root = Path(sys.argv[1]) / "zarr.json"
commits_before, writes_after = map(int, os.environ.get("WAM_KILL", "-1,0").split(","))
real = atomic.atomic_write_bytes
commits = writes = 0
def dying_write(path, data, **kw):
    global commits, writes
    if commits >= commits_before >= 0:
        writes += 1
        if writes == writes_after:
            data = bytes(memoryview(data))
            path.parent.mkdir(parents=True, exist_ok=True)
            (path.parent / f".{path.name}.{os.getpid()}.dead.tmp").write_bytes(data[: max(1, len(data) // 2)])
            os.kill(os.getpid(), signal.SIGKILL)
    real(path, data, **kw)
    commits += Path(path) == root
atomic.atomic_write_bytes = store.atomic_write_bytes = dying_write
write_synthetic_store(sys.argv[1], **eval(sys.argv[2]))
"""


def _child(path: Path, kill: tuple[int, int] = (-1, 0), cfg: dict = CFG) -> subprocess.Popen:
    env = {**os.environ, "WAM_KILL": f"{kill[0]},{kill[1]}"}
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), repr(cfg)], env=env, stderr=subprocess.PIPE
    )


def _committed(path: Path) -> int:
    try:
        return int(json.loads((path / "zarr.json").read_text())["attributes"]["committed_n_episodes"])
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0


def _files(path: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(path)): p.read_bytes()
        for p in sorted(path.rglob("*"))
        if p.is_file() and p.name != LOCK_NAME
    }


def _check_killed_store(path: Path) -> int:
    """The store a killed writer left: validates, opens, shows only whole committed episodes."""
    if not path.exists():
        return 0  # killed while creating it: no store at all, never a half-built one
    assert validate_store(path) == [], validate_store(path)
    s = SampleStore.open(path)
    t = s.episodes_table()
    assert s.n == int(t["n_samples"].sum()) == CFG["n"] * s.n_episodes
    np.testing.assert_array_equal(t["id"], np.arange(s.n_episodes))
    return s.n_episodes


def test_sigkill_mid_episode_then_resume_equals_uninterrupted_run(tmp_path):
    ref = tmp_path / "ref.zarr"
    write_synthetic_store(ref, **CFG)
    path = tmp_path / "killed.zarr"
    rng = np.random.default_rng(0)
    # Deterministic kills: while creating the store, early in the second episode, half-way through a
    # later episode's arrays, and on the commit write itself (past the first episode, whose resizes and
    # context columns add writes, an episode is 21 writes: a chunk per array and table column, then
    # the commit).
    seen = []
    for kill in ((0, 3), (1, 3), (2, 10), (2, 21)):
        proc = _child(path, kill)
        proc.wait(timeout=60)
        assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
        seen.append(_check_killed_store(path))
    # Kills at random moments, once the writer is past a random number of committed episodes.
    for _ in range(2):
        target = _committed(path) + int(rng.integers(1, 3))
        proc = _child(path)
        deadline = time.monotonic() + 60
        while _committed(path) < target and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(float(rng.uniform(0.0, 0.05)))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        seen.append(_check_killed_store(path))
    assert seen == sorted(seen) and seen[-1] < CFG["n_episodes"], seen  # progress, never lost, not finished
    # Resume to the end (test_killed_mid_episode_hides_the_partial_episode shows that such kills
    # leave rows beyond the marker and temporary files for the resumed writer to clean up).
    proc = _child(path)
    assert proc.wait(timeout=60) == 0, proc.stderr.read().decode()
    assert validate_store(path) == []
    assert not list(tmp_path.glob(".killed.zarr.creating-*"))  # the killed creator's build dir is gone
    a, b = SampleStore.open(path), SampleStore.open(ref)
    for name in ARRAYS:
        np.testing.assert_array_equal(a.read(name), b.read(name), err_msg=name)
    assert a.attrs == b.attrs
    for name, col in b.episodes_table().items():
        np.testing.assert_array_equal(a.episodes_table()[name], col, err_msg=name)
    # Byte for byte: every chunk and metadata file equals the uninterrupted run's.
    got, want = _files(path), _files(ref)
    assert sorted(got) == sorted(want)
    assert [k for k in want if got[k] != want[k]] == []


def test_killed_mid_episode_hides_the_partial_episode(tmp_path):
    path = tmp_path / "s.zarr"
    proc = _child(path, (2, 20))  # half-way through the third episode's arrays
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    raw = json.loads((path / "height" / "zarr.json").read_text())["shape"][0]
    s = SampleStore.open(path)
    assert raw > s.n  # the killed episode's rows exist on disk ...
    assert s.read("height").shape[0] == s.n == CFG["n"] * s.n_episodes  # ... but are not visible
    assert validate_store(path) == []
    assert any(p.name.endswith(".tmp") for p in path.rglob("*"))
    write_synthetic_store(path, **CFG)  # resume in-process
    assert not any(p.name.endswith(".tmp") for p in path.rglob("*"))
    assert SampleStore.open(path).n == CFG["n"] * CFG["n_episodes"]


def test_sigkill_of_a_batching_writer_loses_only_waiting_episodes(tmp_path):
    """commit_every = 4: a kill mid-batch leaves the last whole batch; resuming gives the unbatched bytes."""
    cfg = {**CFG, "commit_every": 4}
    ref = tmp_path / "ref.zarr"
    write_synthetic_store(ref, **CFG)
    path = tmp_path / "killed.zarr"
    # After the first commit (4 episodes): mid-way through the next batch's chunk writes, then on the
    # commit of the batch after (a batch is 20 chunk writes and the commit).
    for kill, committed in (((1, 10), 4), ((1, 21), 8)):
        proc = _child(path, kill, cfg)
        proc.wait(timeout=60)
        assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
        assert _check_killed_store(path) == committed
    proc = _child(path, cfg=cfg)
    assert proc.wait(timeout=60) == 0, proc.stderr.read().decode()
    assert validate_store(path) == []
    got, want = _files(path), _files(ref)
    assert sorted(got) == sorted(want)
    assert [k for k in want if got[k] != want[k]] == []
