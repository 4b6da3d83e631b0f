"""``wam validate`` and ``wam inspect`` on real stores."""

from __future__ import annotations

import json

import numpy as np
import pytest
import zarr

from wam.cli.main import main
from wam.schemas.synthetic import write_synthetic_store


@pytest.fixture
def store(tmp_path):
    path = tmp_path / "s.zarr"
    write_synthetic_store(path, n_episodes=5, n=3, roi_cells=20)
    return path


def test_validate_accepts_a_good_store(store, capsys):
    assert main(["validate", str(store)]) == 0
    assert "valid (15 samples, 5 episodes" in capsys.readouterr().out


def test_validate_lists_violations_and_exits_nonzero(store, capsys):
    arr = zarr.open_array(store=zarr.storage.LocalStore(store), path="sweep", mode="r+")
    arr[4, 0, 0] = 3
    assert main(["validate", str(store)]) == 1
    out = capsys.readouterr().out
    assert "[sweep_not_binary]" in out and "samples [4]" in out
    assert main(["validate", "--json", str(store)]) == 1
    report = json.loads(capsys.readouterr().out)
    assert not report["valid"] and report["violations"][0]["samples"] == [4]


def test_validate_missing_store(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "none.zarr")]) == 1
    assert "store_missing" in capsys.readouterr().out


def test_inspect_prints_counts_ranges_norm_and_draws_png(store, tmp_path, capsys):
    png = tmp_path / "grid.png"
    assert main(["inspect", str(store), "--png", str(png), "--samples", "3"]) == 0
    out = capsys.readouterr().out
    for word in ("synthetic", "train", "val", "test", "s_H", "dig_depth", "wam.schemas.synthetic"):
        assert word in out
    assert png.stat().st_size > 10_000
    from matplotlib.image import imread

    img = imread(png)
    assert img.shape[0] > 400 and img.shape[1] > 800 and np.ptp(img[..., :3]) > 0.5


def test_inspect_json_counts_agree_with_the_store(store, capsys):
    assert main(["inspect", "--json", str(store)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["samples"] == 15 and s["episodes"] == 5
    assert sum(c["samples"] for c in s["splits"].values()) == 15
    assert sum(c["groups"] for c in s["splits"].values()) == 5
    lo, hi = s["ranges"]["dig_depth"]
    assert lo >= 0 and hi > 0


def test_inspect_quality_shares_match_a_direct_count(store, capsys):
    from wam.schemas.store import SampleStore

    assert main(["inspect", "--json", str(store)]) == 0
    s = json.loads(capsys.readouterr().out)
    st = SampleStore.open(store)
    valid, sweep = st.read("valid", slice(None)) == 1, st.read("sweep", slice(None)) == 1
    moved = valid & (np.abs(st.read("delta_h", slice(None))) >= st.tau_h_m)
    assert s["changed_fraction"] == pytest.approx(moved.sum() / valid.sum())
    outside = valid & ~sweep
    assert s["changed_outside_sweep_fraction"] == pytest.approx((moved & outside).sum() / outside.sum())
    vv = st.read("volume_valid", slice(None)) == 1
    fill = st.read("volume", slice(None))[vv].mean() / st.bucket_capacity_m3
    assert s["mean_fill"] == pytest.approx(fill, rel=1e-5)


def test_inspect_bad_store_is_one_clear_error(tmp_path, capsys):
    (tmp_path / "x.zarr").mkdir()
    assert main(["inspect", str(tmp_path / "x.zarr")]) == 1
    assert "zarr.json is missing" in capsys.readouterr().err
