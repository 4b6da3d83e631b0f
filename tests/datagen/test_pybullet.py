"""wam generate chrono-style: pybullet scoops written as Chrono files, converted back, resumed."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pybullet")

from wam.adapters.chrono import convert_chrono
from wam.datagen.pybullet.episode import SimConfig
from wam.datagen.pybullet.generate import generate_chrono_style
from wam.schemas.store import SampleStore
from wam.schemas.validate import validate_store

FORMATS = ("gpu-csv", "gpu-hdf5", "deme-csv")
# Coarse spheres (0.3 m) on a small section: one scoop simulates in ~10 s of CPU.
SMALL = SimConfig(radius_m=0.3, spread=0.0, section_m=8.0)
KEYS = ("height", "normals", "sweep", "dig_depth", "delta_h", "valid", "volume", "roi_pose", "action",
        "split")


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    root = tmp_path_factory.mktemp("chrono_style")
    outs = [root / f for f in FORMATS]
    summary = generate_chrono_style(outs, formats=FORMATS, episodes=1, scoops=1, config=SMALL, seed=3)
    return root, outs, summary


def _arrays(path):
    s = SampleStore.open(path)
    return {k: s.read(k) for k in KEYS}


def test_one_episode_in_three_formats_converts_to_identical_arrays(episode, tmp_path):
    _, outs, summary = episode
    assert summary["simulated_episodes"] == 1
    arrays = []
    for out in outs:
        report = convert_chrono(out, out=tmp_path / out.name, profile=out / "profile.yaml")
        assert len(report.converted) == 1, report.summary()
        arrays.append(_arrays(tmp_path / out.name))
        assert validate_store(tmp_path / out.name) == []
    for other in arrays[1:]:
        for key in KEYS:
            np.testing.assert_array_equal(other[key], arrays[0][key], err_msg=key)


def test_converted_labels_match_the_simulation_and_close_with_the_maps(episode, tmp_path):
    _, outs, _ = episode
    meta = json.loads((outs[0] / "episode_000000" / "episode.json").read_text())
    convert_chrono(outs[0], out=tmp_path / "s", profile=outs[0] / "profile.yaml")
    a = _arrays(tmp_path / "s")
    # The converter finds the load from the files alone: the simulator's own count of the spheres in
    # the bucket at the end of the lift, to float32 rounding of the positions.
    assert a["volume"][0] == pytest.approx(meta["simulator"]["loaded_m3"][0], rel=1e-5)
    assert a["volume"][0] > 0.0
    np.testing.assert_allclose(a["action"][0], meta["actions"][0])
    assert a["split"][0] == {"train": 0, "val": 1, "test": 2}[meta["split"]]
    # The maps hold the spheres' bank volume, the load's measure: the map drop is the load, less
    # nothing but spheres that left the ROI (the bed the bucket loosens or pushes aside stays counted).
    dug = a["dig_depth"][0] > 0
    assert dug.any()
    assert float(np.nansum(a["delta_h"][0][dug])) < 0.0
    drop = -float(np.nansum(a["delta_h"][0])) * 0.2 * 0.2
    assert drop == pytest.approx(float(a["volume"][0]), rel=0.03)


def test_resume_skips_complete_folders_and_committed_episodes(episode, tmp_path):
    _, outs, _ = episode
    out = tmp_path / "runs"
    out.mkdir()
    shutil.copytree(outs[0] / "episode_000000", out / "episode_000000")
    (out / ".episode_000001.tmp").mkdir()  # a killed worker's half-written folder
    store = tmp_path / "store"
    kw = {"formats": "gpu-csv", "episodes": 1, "scoops": 1, "store": store, "config": SMALL, "seed": 3}
    first = generate_chrono_style(out, **kw)
    assert first["simulated_episodes"] == 0 and first["scoops_stored"] == 1
    again = generate_chrono_style(out, **kw)
    assert again["simulated_episodes"] == 0 and again["scoops_stored"] == 0
    assert len(SampleStore.open(store)) == 1
    frames = tmp_path / "frames_of_a_stored_episode"
    shutil.move(out / "episode_000000", frames)  # converted frames deleted: the store's episode stands
    gone = generate_chrono_style(out, **kw)
    assert gone["simulated_episodes"] == 0 and gone["scoops_stored"] == 0
    shutil.move(frames, out / "episode_000000")
    convert_chrono(out, out=tmp_path / "direct", profile=out / "profile.yaml")
    a, b = _arrays(store), _arrays(tmp_path / "direct")
    for key in KEYS:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_gpu_formats_refuse_a_radius_spread(tmp_path):
    from wam.errors import InputError

    with pytest.raises(InputError, match="one sphere radius"):
        generate_chrono_style(tmp_path, formats="gpu-csv", episodes=1, scoops=1,
                              config=replace(SMALL, spread=0.1))


@pytest.mark.slow
def test_same_seed_same_files_for_any_workers(tmp_path):
    a = generate_chrono_style(tmp_path / "a", formats="deme-csv", episodes=2, scoops=1, workers=1,
                              config=replace(SMALL, spread=0.1), seed=5)
    b = generate_chrono_style(tmp_path / "b", formats="deme-csv", episodes=2, scoops=1, workers=2,
                              config=replace(SMALL, spread=0.1), seed=5)
    assert a["simulated_episodes"] == b["simulated_episodes"] == 2
    for f in sorted((tmp_path / "a").rglob("*.csv")):
        assert f.read_bytes() == (tmp_path / "b" / f.relative_to(tmp_path / "a")).read_bytes(), f


@pytest.mark.slow
def test_rolling_friction_raises_the_repose_angle():
    from wam.datagen.pybullet.calibrate import measure_repose_angle
    from wam.datagen.pybullet.materials import PYBULLET_PRESETS

    base = PYBULLET_PRESETS["dry_sand"]
    free = measure_repose_angle(replace(base, rolling_friction=0.0))
    held = measure_repose_angle(replace(base, rolling_friction=0.3))
    assert held.angle_deg > 33.0
    assert held.peak_height_m > 1.5 * free.peak_height_m


def test_a_scoop_simulates_the_spheres_near_the_bucket_and_holds_the_rest():
    from wam.datagen.pybullet.episode import active_region
    from wam.datagen.pybullet.materials import PYBULLET_PRESETS
    from wam.datagen.pybullet.scene import SphereScene
    from wam.geometry.bucket import DEFAULT_BUCKET, BucketPose
    from wam.geometry.grid import HeightGrid

    bed = HeightGrid(np.full((30, 30), 1.5), 0.0, 0.0, 0.3)  # a 9 m x 9 m slab, 1.5 m deep
    scene = SphereScene(bed, material=PYBULLET_PRESETS["gravel"], radius_m=0.3, spread=0.0, dt_s=1 / 60,
                        bucket=DEFAULT_BUCKET, seed=0)
    try:
        # The bucket drags along y = 2 m, its lip 0.5 m into the bed.
        poses = BucketPose(np.array([[x, 2.0, 1.0] for x in np.linspace(1.0, 4.0, 7)]),
                           np.zeros(7), np.zeros(7), np.zeros(7))
        c = scene.positions()
        active = active_region(c, poses, DEFAULT_BUCKET, margin_m=1.0, depth_m=0.2)
        far = (c[:, 0] > 6.0) | (c[:, 1] > 5.0)  # more than 1 m beyond the body's ground, every way
        deep = c[:, 2] < 1.0 - 0.2  # the lip (the lowest point of the level bucket) is at 1 m
        assert active.any() and not active[far | deep].any()
        assert active[(np.abs(c[:, 1] - 2.0) < 1.0) & (np.abs(c[:, 0] - 2.5) < 1.0) & ~deep].all()
        scene.set_active(active)
        scene.step(30)
        moved = np.linalg.norm(scene.positions() - c, axis=1)
        assert np.all(moved[~active] == 0.0)
        assert moved[active].max() > 0.0  # the simulated ones settle
    finally:
        scene.close()


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["gravel", "moist_sand"])
def test_the_steep_presets_come_to_rest_at_their_angle(preset):
    from wam.datagen.pybullet.calibrate import measure_repose_angle
    from wam.datagen.pybullet.materials import PYBULLET_PRESETS

    mat = PYBULLET_PRESETS[preset]
    m = measure_repose_angle(mat)
    assert m.at_rest
    assert m.angle_deg == pytest.approx(mat.repose_angle_deg, abs=1.5)  # cones scatter by ~0.6 degrees
