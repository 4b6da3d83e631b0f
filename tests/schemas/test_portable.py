"""A store is self-describing for tools outside wam: xarray, netCDF, CF-style attributes, UDUNITS units."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wam.geometry.roi import roi_spec
from wam.schemas.sample import ARRAYS, COORDINATES, SPLIT_NAMES
from wam.schemas.store import SampleStore, StoreWriter
from wam.schemas.store.attributes import STATS_FILE, load_accumulator, write_accumulator
from wam.schemas.synthetic import synthetic_episode, write_synthetic_store
from wam.schemas.validate import validate_store

xr = pytest.importorskip("xarray")


def test_root_attributes_are_flat_and_the_accumulator_lives_in_stats_json(store_path):
    attrs = json.loads((store_path / "zarr.json").read_text())["attributes"]
    for key, value in attrs.items():
        flat = isinstance(value, str | int | float) and not isinstance(value, bool)
        flat = flat or (isinstance(value, list) and all(isinstance(v, int | float) for v in value))
        assert flat, (key, value)
    assert "split" not in attrs and "norm_accumulator" not in attrs  # split is a variable's name
    stats = json.loads((store_path / STATS_FILE).read_text())
    assert len(json.dumps(attrs)) < len(json.dumps(stats))  # the histograms are no attribute
    # The finished train-split stats stay in the attributes, and read back nested.
    s = SampleStore.open(store_path)
    assert attrs["norm_mean"] == s.norm["mean"] and attrs["norm_std"] == s.norm["std"]
    assert s.norm["channels"][0] == "height" and s.attrs["split"]["method"] == "hash"
    assert load_accumulator(store_path, attrs)["n_samples"] == s.norm["n_train_samples"]


def test_xarray_store_exports_to_netcdf_and_reads_back_identical(store_path, tmp_path):
    pytest.importorskip("h5netcdf")
    ds = xr.open_zarr(store_path).load()
    out = tmp_path / "s.nc"
    ds.to_netcdf(out)  # the default engine: h5netcdf here
    with xr.open_dataset(out, engine="h5netcdf") as back:
        xr.testing.assert_identical(back.load(), ds)
    assert ds.attrs["domain"] == "synthetic" and ds.attrs["committed_n_samples"] == 24


@pytest.mark.parametrize("roi_cells", [16, 300])
def test_x_and_y_are_the_roi_cell_centres_in_metres(tmp_path, roi_cells):
    path = tmp_path / "s.zarr"
    with StoreWriter(path, domain="synthetic", roi_cells=roi_cells, bucket_capacity_m3=6.0, tau_h_m=0.02,
                     provenance={"generator": "test"}) as w:
        w.append_episode(0, synthetic_episode(np.random.default_rng(0), 1, roi_cells))
    ds = xr.open_zarr(path)
    want_x, want_y = roi_spec(roi_cells).cell_centers_local()
    np.testing.assert_allclose(ds["x"].values, want_x, atol=1e-12)
    np.testing.assert_allclose(ds["y"].values, want_y, atol=1e-12)
    assert ds["height"].dims == ("sample", "x", "y") and ds["x"].attrs["units"] == "m"
    if roi_cells == 300:  # Global-60 is world-fixed over [0, 60] m
        assert ds["x"].values[0] == pytest.approx(0.1) and ds["y"].values[-1] == pytest.approx(59.9)
    else:  # a local ROI starts 1 m behind the lip and is centred on it
        assert ds["x"].values[0] == pytest.approx(-0.9) and ds["y"].values.mean() == pytest.approx(0.0)
    assert validate_store(path) == []


def test_every_variable_has_udunits_units_a_long_name_and_cf_flags(store_path):
    cf_units = pytest.importorskip("cf_units")
    ds = xr.open_zarr(store_path)
    assert set(ds.variables) == set(ARRAYS) | set(COORDINATES)
    for name, var in ds.variables.items():
        assert var.attrs.get("long_name"), name
        if name == "roi_pose":  # metres and radians: one unit per column
            units = var.attrs["column_units"].split()
            assert var.attrs["column_names"].split() == ["x", "y", "heading"] and "units" not in var.attrs
            assert len(units) == ds.sizes["pose"]
        else:
            units = [var.attrs["units"]]
        for u in units:
            cf_units.Unit(u)  # raises on a string UDUNITS cannot parse
    assert cf_units.Unit(ds["volume"].attrs["units"]).convert(1.0, "L") == pytest.approx(1000.0)
    assert ds["split"].attrs["flag_meanings"].split() == list(SPLIT_NAMES)
    for name in ("split", "valid", "sweep"):
        values, meanings = ds[name].attrs["flag_values"], ds[name].attrs["flag_meanings"].split()
        assert len(values) == len(meanings) and set(np.unique(ds[name].values)) <= set(values)


def test_a_commit_killed_after_writing_stats_json_leaves_the_named_accumulator(store_path):
    raw = json.loads((store_path / "zarr.json").read_text())["attributes"]
    acc = load_accumulator(store_path, raw)
    newer = {**acc, "n_samples": acc["n_samples"] + 1}
    # What a commit writes before replacing the root; the root (not rewritten here) still names `acc`.
    write_accumulator(store_path, newer, raw["norm_accumulator_digest"], durable=False)
    assert load_accumulator(store_path, raw) == acc
    assert validate_store(store_path) == []
    write_synthetic_store(store_path, n_episodes=7)  # resumes and appends
    assert SampleStore.open(store_path).n_episodes == 7 and validate_store(store_path) == []
    stats = json.loads((store_path / STATS_FILE).read_text())
    assert len(stats["accumulators"]) == 1  # the closed writer keeps only the current one
