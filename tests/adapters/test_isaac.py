"""``wam generate dem --usd-out`` -> ``wam convert isaac`` reproduces the direct DEM store; bad stages fail
with one clear error and leave no store."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("warp")
pytest.importorskip("pxr")

from wam.errors import InputError

ARRAYS = ("height", "normals", "sweep", "dig_depth", "delta_h", "valid", "volume", "volume_valid",
          "remaining_ratio", "episode", "step")


@pytest.fixture(scope="module")
def dem_run(tmp_path_factory):
    from wam.cli.main import main

    root = tmp_path_factory.mktemp("dem")
    rc = main(["generate", "dem", "--out", str(root / "dem.zarr"), "--episodes", "1", "--scoops", "2",
               "--device", "cpu", "--radius", "0.3", "--section", "8", "--settle", "1.5", "--seed", "2",
               "--usd-out", str(root / "usd"), "--no-progress", "-q"])
    assert rc == 0
    return root


def _compare(a, b):
    assert len(a) == len(b) > 0
    for name in ARRAYS:
        x, y = a.read(name).astype(np.float64), b.read(name).astype(np.float64)
        assert x.shape == y.shape, name
        assert np.array_equal(np.isnan(x), np.isnan(y)), name
        np.testing.assert_allclose(np.nan_to_num(y), np.nan_to_num(x), atol=1e-5, rtol=1e-6, err_msg=name)
    pa, pb = a.read("roi_pose").astype(np.float64), b.read("roi_pose").astype(np.float64)
    np.testing.assert_allclose(pb[:, :2], pa[:, :2], atol=1e-4)
    dh = np.angle(np.exp(1j * (pb[:, 2] - pa[:, 2])))  # a heading is an angle: compare modulo 2 pi
    assert np.abs(dh).max() < 1e-5


def test_generate_dem_store_is_valid_and_keeps_the_draft(dem_run):
    from wam.schemas.store import SampleStore
    from wam.schemas.validate import validate_store

    assert validate_store(dem_run / "dem.zarr") == []
    store = SampleStore.open(dem_run / "dem.zarr")
    assert store.domain == "dem" and len(store) == 2
    vol = store.read("volume")
    assert np.all(vol > 0.5), vol  # both scoops cut the face and load
    ratio = store.read("remaining_ratio")
    assert ratio[0] == 1.0 and 0.5 < ratio[1] < 1.0
    prov = store.provenance
    assert prov["simulator"]["warp"] and prov["config"]["radius_m"] == 0.3
    # The draft force of every scoop is in the episode's context (a JSON column of the episode table).
    draft = json.loads(str(store.episodes_table()["draft_force"][0]))
    assert len(draft) == 2 and all(d["peak_n"] > 0 and len(d["series_n"]) > 10 for d in draft)


def test_a_store_of_another_dem_generator_version_is_never_resumed(dem_run, tmp_path):
    import shutil

    from wam.datagen.dem.generate import GENERATOR_VERSION, generate_dem
    from wam.schemas.store import SampleStore
    from wam.schemas.store.attributes import decode_attrs, encode_attrs

    assert SampleStore.open(dem_run / "dem.zarr").provenance["generator_version"] == GENERATOR_VERSION
    old = tmp_path / "old.zarr"
    shutil.copytree(dem_run / "dem.zarr", old)
    meta = json.loads((old / "zarr.json").read_text())
    attrs = decode_attrs(meta["attributes"])
    del attrs["provenance"]["generator_version"]  # a store from before the version (top-surface maps)
    meta["attributes"] = encode_attrs(attrs)
    (old / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="generator version 1"):
        generate_dem(old, episodes=2, scoops=2, radius_m=0.3, section_m=8.0, seed=2, progress=False)
    assert len(SampleStore.open(old)) == 2


def test_usd_round_trip_reproduces_the_dem_store(dem_run, tmp_path):
    from wam.cli.main import main
    from wam.schemas.store import SampleStore
    from wam.schemas.validate import validate_store

    out = tmp_path / "isaac.zarr"
    assert main(["convert", "isaac", str(dem_run / "usd"), "--out", str(out), "-q"]) == 0
    assert validate_store(out) == []
    _compare(SampleStore.open(dem_run / "dem.zarr"), SampleStore.open(out))


def test_y_up_centimetre_stage_reads_like_the_z_up_one(dem_run, tmp_path):
    """A stage in cm with Y up (its content under a root rotation and scale) gives the same samples."""
    from pxr import Gf, Usd, UsdGeom

    from wam.cli.main import main
    from wam.schemas.store import SampleStore

    src = next((dem_run / "usd").glob("*.usda"))
    dst = tmp_path / "yup" / src.name
    dst.parent.mkdir()
    stage = Usd.Stage.Open(str(src))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    world = UsdGeom.Xformable(stage.GetPrimAtPath("/World"))
    world.AddRotateXOp().Set(-90.0)  # Z-up content in a Y-up world
    world.AddScaleOp().Set(Gf.Vec3f(100.0, 100.0, 100.0))  # metres as centimetres
    stage.GetRootLayer().Export(str(dst))
    out = tmp_path / "yup.zarr"
    assert main(["convert", "isaac", str(dst.parent), "--out", str(out), "-q"]) == 0
    _compare(SampleStore.open(dem_run / "dem.zarr"), SampleStore.open(out))


def _stage(path, *, particles=True, samples=True, bucket=True, bucket_samples=True, up="Z", mpu=1.0):
    from pxr import Gf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up)
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    UsdGeom.Xform.Define(stage, "/World")
    if particles:
        prim = UsdGeom.Points.Define(stage, "/World/Particles")
        prim.CreateWidthsAttr(Vt.FloatArray([0.2] * 50))
        pts = prim.GetPointsAttr()
        value = Vt.Vec3fArray.FromNumpy(np.random.default_rng(0).uniform(0, 2, (50, 3)).astype(np.float32))
        if samples:
            pts.Set(value, 0.0)
            pts.Set(value, 10.0)
        else:
            pts.Set(value)
    if bucket:
        op = UsdGeom.Xform.Define(stage, "/World/Bucket").AddTranslateOp()
        if bucket_samples:
            op.Set(Gf.Vec3d(0, 0, 0), 0.0)
            op.Set(Gf.Vec3d(1, 0, 0), 10.0)
        else:
            op.Set(Gf.Vec3d(0, 0, 0))
    stage.GetRootLayer().Save()
    return path


@pytest.mark.parametrize(("kwargs", "profile", "message"), [
    ({"particles": False}, {}, "no particle set"),
    ({"samples": False}, {}, "/World/Particles.points has no time samples"),
    ({"bucket": False}, {}, "no bucket prim /World/Bucket"),
    ({"bucket_samples": False}, {}, "/World/Bucket: its xform ops have no time samples"),
    ({"mpu": 0.01}, {"expect_meters_per_unit": 1.0}, "metersPerUnit is 0.01"),
    ({"up": "Y"}, {"expect_up_axis": "Z"}, "upAxis is Y"),
    ({}, {"particles_prim": "/World/Sand"}, "no particle prim /World/Sand"),
])
def test_bad_stage_is_one_clear_error_and_no_store(tmp_path, kwargs, profile, message):
    import yaml

    from wam.adapters.isaac.convert import convert_isaac

    stage = _stage(tmp_path / "bad.usda", **kwargs)
    prof = tmp_path / "profile.yaml"
    prof.write_text(yaml.safe_dump(profile))
    out = tmp_path / "out.zarr"
    with pytest.raises(InputError, match=message.replace(".", r"\.")) as err:
        convert_isaac([stage], out=out, profile=prof)
    assert str(stage) in str(err.value) and "\n" not in str(err.value)
    assert not out.exists()


def test_unknown_profile_key_is_an_error(tmp_path):
    from wam.adapters.isaac.profile import load_profile

    prof = tmp_path / "p.yaml"
    prof.write_text("segmentation:\n  min_dwel_s: 1\n")
    with pytest.raises(InputError, match="min_dwel_s"):
        load_profile(prof)


def test_particle_attribute_priority_and_point_instancer(tmp_path):
    """simulationPoints wins over points; a PointInstancer's positions are read when nothing else is;
    every time sample is read and moved to the world by the prim's transform."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    from wam.adapters.isaac.profile import load_profile
    from wam.adapters.isaac.stage import read_stage

    sim = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], np.float32)
    for kind in ("physx", "instancer"):
        path = tmp_path / f"{kind}.usda"
        stage = Usd.Stage.CreateNew(str(path))
        UsdGeom.SetStageUpAxis(stage, "Z")
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)  # unauthored, a stage is in centimetres
        if kind == "physx":
            pts = UsdGeom.Points.Define(stage, "/World/Set")
            pts.CreateWidthsAttr(Vt.FloatArray([0.2, 0.2]))
            pts.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(sim * 0), 0.0)
            attr = pts.GetPrim().CreateAttribute("physxParticle:simulationPoints",
                                                 Sdf.ValueTypeNames.Point3fArray)
        else:
            inst = UsdGeom.PointInstancer.Define(stage, "/World/Set")
            inst.GetPrim().CreateAttribute("widths", Sdf.ValueTypeNames.FloatArray).Set(Vt.FloatArray([0.2]))
            attr = inst.GetPositionsAttr()
        UsdGeom.Xformable(stage.GetPrimAtPath("/World/Set")).AddTranslateOp().Set(Gf.Vec3d(10.0, 0.0, 0.0))
        for t in (0.0, 24.0):
            attr.Set(Vt.Vec3fArray.FromNumpy(sim + t / 24.0), t)
        op = UsdGeom.Xform.Define(stage, "/World/Bucket").AddTranslateOp()
        op.Set(Gf.Vec3d(0, 0, 0), 0.0)
        op.Set(Gf.Vec3d(1, 0, 0), 24.0)
        stage.GetRootLayer().Save()
        data = read_stage(path, load_profile())
        assert data.particles.shape == (2, 2, 3)
        np.testing.assert_allclose(data.particles[1], sim + 1.0 + [10.0, 0.0, 0.0])
        np.testing.assert_allclose(data.particle_t_s, [0.0, 24.0 / stage.GetTimeCodesPerSecond()])
        np.testing.assert_allclose(data.radii_m, 0.1, rtol=1e-6)
        np.testing.assert_allclose(data.bucket_lip[:, 0], [0.0, 1.0])
