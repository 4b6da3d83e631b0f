"""One atomic write for every file wam writes: a failed write leaves the old file and no temp file."""

from __future__ import annotations

import numpy as np
import pytest

from wam.schemas.atomic_store import atomic_write, atomic_write_text, remove_stale_temp_files


def test_failed_write_keeps_old_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "config.json"
    atomic_write_text(path, "old")

    def broken(f):
        f.write(b"half a fi")
        raise RuntimeError("disk went away")

    with pytest.raises(RuntimeError):
        atomic_write(path, broken)
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json"]


def test_npz_through_a_file_object_keeps_the_name(tmp_path):
    path = tmp_path / "cache.bin"  # np.savez would append .npz to a file name, not to a file object
    atomic_write(path, lambda f: np.savez(f, a=np.arange(3)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache.bin"]
    assert np.load(path)["a"].tolist() == [0, 1, 2]


def test_exclusive_refuses_an_existing_file(tmp_path):
    path = tmp_path / "x"
    atomic_write(path, lambda f: f.write(b"1"), exclusive=True)
    with pytest.raises(FileExistsError):
        atomic_write(path, lambda f: f.write(b"2"), exclusive=True)
    assert path.read_bytes() == b"1"
    assert remove_stale_temp_files(tmp_path) == 0
