"""``wam view``: a store's episode as a Rerun recording that the rerun tool loads."""

from __future__ import annotations

import subprocess
import sys

import pytest

from wam.cli.main import main
from wam.schemas.synthetic import write_synthetic_store

rerun = pytest.importorskip("rerun")


def test_view_writes_a_loadable_recording_with_every_entity(tmp_path, capsys):
    store = tmp_path / "store"
    write_synthetic_store(store, n_episodes=3, n=4, roi_cells=16)
    out = tmp_path / "ep1.rrd"
    assert main(["view", str(store), "--episode", "1", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    verify = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print", str(out)],
                             capture_output=True, text=True, timeout=120).stdout
    for entity in ("terrain", "sweep", "cut_floor", "approach", "images/delta_h", "scalars/volume"):
        assert f"episode_1/{entity}" in printed or f"episode_1/world/roi/{entity}" in printed, entity
    assert "episode_0/" not in printed

    assert main(["view", str(store), "--episode", "9", "--out", str(tmp_path / "x.rrd")]) == 1
    assert "no episode 9" in capsys.readouterr().err
