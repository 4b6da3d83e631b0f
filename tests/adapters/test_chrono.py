"""wam convert chrono on scripted Chrono runs: formats, tool sources, events, closure and bad input."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import yaml

from wam.adapters.chrono import convert_chrono, load_profile
from wam.adapters.chrono.formats import write_particle_frame, write_pose_log, write_vtk_mesh
from wam.datagen.pybullet.scene import quaternion_wxyz
from wam.errors import InputError
from wam.geometry.bucket import DEFAULT_BUCKET, BucketPose
from wam.schemas.store import SampleStore
from wam.schemas.validate import validate_store

R = 0.2  # sphere radius [m]
DT = 0.1  # frame time step [s]
PARK = np.array([4.0, 0.0, 30.0])
SUFFIX = {"gpu-csv": ".csv", "gpu-hdf5": ".h5", "deme-csv": ".csv"}


def _bed() -> np.ndarray:
    """A cubic lattice of spheres filling x in [0, 8], y in [-4, 4], z in [0, 1.2] (top at 1.2 m)."""
    xs = (np.arange(20) + 0.5) * 2 * R
    ys = -4.0 + (np.arange(20) + 0.5) * 2 * R
    zs = (np.arange(3) + 0.5) * 2 * R
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)


def _scoop_poses(x_start: float, z_cut: float) -> list[tuple[np.ndarray, float]]:
    """Lip positions and pitches of a scripted scoop driving along -x (heading pi)."""
    poses = []
    for x in np.arange(x_start, 6.0 - 1e-9, -0.1):  # approach and cut at 1 m/s
        poses.append((np.array([x, 0.0, z_cut]), 0.0))
    for k in range(1, 16):  # curl 1.2 rad nose up in 1.5 s, the lip rising
        poses.append((np.array([6.0, 0.0, z_cut + 0.03 * k]), -1.2 * k / 15))
    for k in range(1, 11):  # lift 1.5 m in 1 s
        poses.append((np.array([6.0 + 0.05 * k, 0.0, z_cut + 0.45 + 0.15 * k]), -1.2))
    return poses


def write_run(folder, *, formats=("gpu-csv",), air_pass: bool = True, to_file=lambda p: p, scale=1.0):
    """A scripted run: dwell, a scoop taking the spheres of x in [6, 8], |y| < 1.6, z > 0.4, dwell, and
    (``air_pass``) a pass of the bucket over the bed that never cuts, dwell. ``to_file`` maps world
    points to the files' axes and units (``scale`` for radii). Returns the removed count."""
    bed = _bed()
    take = (bed[:, 0] > 6.0) & (np.abs(bed[:, 1]) < 1.6) & (bed[:, 2] > 0.4)
    frames: list[tuple[np.ndarray, BucketPose]] = []
    park = BucketPose(PARK, 0.0, 0.0, 0.0)
    frames += [(bed, park)] * 10
    scoop = _scoop_poses(10.0, 0.6)
    for lip, pitch in scoop[:-1]:
        frames.append((bed, BucketPose(lip, math.pi, pitch, 0.0)))
    end = BucketPose(scoop[-1][0], math.pi, scoop[-1][1], 0.0)
    # The load: the removed spheres at points inside the bucket at the end of the lift.
    axes = (np.arange(-2.0, 0.5, 0.25), np.arange(-1.5, 1.6, 0.25), np.arange(0.0, 1.6, 0.25))
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = g[DEFAULT_BUCKET.contains(g)]
    load = end.to_world(inside[: int(take.sum())])
    assert len(load) == int(take.sum())
    frames.append((np.concatenate([bed[~take], load]), end))
    after = bed[~take]
    frames += [(after, park)] * 10
    if air_pass:
        for lip, pitch in _scoop_poses(10.0, 3.0):
            frames.append((after, BucketPose(lip, math.pi, pitch, 0.0)))
        frames += [(after, park)] * 10
    mesh = DEFAULT_BUCKET.mesh()
    rows = []
    for fmt in formats:
        out = folder / fmt
        out.mkdir(parents=True)
        for k, (pts, pose) in enumerate(frames):
            write_particle_frame(out / f"step{k:06d}{SUFFIX[fmt]}", fmt, to_file(pts),
                                 np.full(len(pts), R * scale), np.zeros_like(pts))
            verts = to_file(pose.to_world(np.asarray(mesh.vertices)))
            write_vtk_mesh(out / f"step{k:06d}_mesh.vtk", verts, mesh.faces)
            if fmt == formats[0]:
                rows.append([k * DT, *pose.lip_xyz, *quaternion_wxyz(pose.rotation())])
        write_pose_log(out / "tool_pose.csv", np.array(rows))
    return int(take.sum())


def _profile(path, **changes):
    data = {"particles": {"radius": R}, "frame_dt_s": DT}
    for key, value in changes.items():
        section, _, name = key.partition("__")
        if name:
            data.setdefault(section, {})[name] = value
        else:
            data[section] = value
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("chrono_runs")
    removed = write_run(root, formats=("gpu-csv", "gpu-hdf5", "deme-csv"))
    return root, removed


def _arrays(store):
    s = SampleStore.open(store)
    return {k: s.read(k) for k in ("height", "normals", "sweep", "dig_depth", "delta_h", "valid", "volume",
                                   "roi_pose", "step")}


def test_formats_and_tool_sources_convert_to_identical_arrays(runs, tmp_path):
    root, _ = runs
    prof = _profile(tmp_path / "p.yaml")
    stores = {}
    for fmt in ("gpu-csv", "gpu-hdf5", "deme-csv"):
        report = convert_chrono(root / fmt, out=tmp_path / fmt, profile=prof)
        assert len(report.converted) == 1
        stores[fmt] = _arrays(tmp_path / fmt)
    log = _profile(tmp_path / "log.yaml", tool__source="pose_log")
    convert_chrono(root / "gpu-csv", out=tmp_path / "log", profile=log)
    stores["pose_log"] = _arrays(tmp_path / "log")
    ref = stores["gpu-csv"]
    for name in ("gpu-hdf5", "deme-csv"):
        for key, value in stores[name].items():
            np.testing.assert_array_equal(value, ref[key], err_msg=f"{name}: {key}")
    # The pose log's quaternions and the meshes' rigid fit agree to rounding.
    for key, value in stores["pose_log"].items():
        np.testing.assert_allclose(value, ref[key], atol=1e-5, err_msg=f"pose_log: {key}")
    assert validate_store(tmp_path / "gpu-csv") == []


def test_clump_file_with_one_sphere_templates_reads_like_spheres(runs, tmp_path):
    root, _ = runs
    src = root / "deme-csv"
    dst = tmp_path / "clumps"
    shutil.copytree(src, dst)
    for f in sorted(dst.glob("step??????.csv")):
        data = np.loadtxt(f, delimiter=",", skiprows=1, ndmin=2)
        n = len(data)
        table = np.column_stack([data[:, :3], np.ones(n), np.zeros((n, 3)), np.zeros(n)])
        np.savetxt(f, table, fmt="%.9g", delimiter=",", header="X,Y,Z,Qw,Qx,Qy,Qz,clump_type", comments="")
    prof = _profile(tmp_path / "p.yaml", particles={"radius": R, "clump_templates": {0: [[0, 0, 0, R]]}})
    convert_chrono(dst, out=tmp_path / "c", profile=prof)
    convert_chrono(src, out=tmp_path / "s", profile=_profile(tmp_path / "q.yaml"))
    a, b = _arrays(tmp_path / "c"), _arrays(tmp_path / "s")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_labels_close_with_the_maps_and_the_air_pass_is_reported(runs, tmp_path):
    root, removed = runs
    # Bank-volume maps (the default) hold the measure the load is counted in, so they close on it at
    # any packing fraction: 0.6 here, though the bed is a cubic lattice of solid fraction pi / 6.
    prof = _profile(tmp_path / "p.yaml", packing_fraction=0.6)
    report = convert_chrono(root / "gpu-csv", out=tmp_path / "s", profile=prof,
                            report_path=tmp_path / "r.json")
    a = _arrays(tmp_path / "s")
    volume = float(a["volume"][0])
    assert volume == pytest.approx(removed * 4.0 / 3.0 * math.pi * R**3 / 0.6, rel=1e-5)
    drop = -float(np.nansum(a["delta_h"][0])) * 0.2 * 0.2
    assert drop == pytest.approx(volume, rel=0.02)
    assert int(a["valid"][0].sum()) > 0.5 * a["valid"][0].size
    (skip,) = report.skipped
    assert skip.reason.startswith("no cut")
    saved = json.loads((tmp_path / "r.json").read_text())
    assert saved["converted"] == 1 and saved["skipped"] == 1 and saved["scoops"][1]["reason"] == skip.reason


def test_top_surface_maps_drop_by_the_bed_volume_the_cut_took(runs, tmp_path):
    root, removed = runs
    # The top surface sees the lattice's own bulk volume, (2 r)^3 a sphere, whatever the profile's
    # packing fraction: it closes on the load only at the bed's packing (pi / 6), not at 0.6.
    for phi in (math.pi / 6, 0.6):
        prof = _profile(tmp_path / f"top{phi:.3f}.yaml", packing_fraction=phi, heightmap__surface="top")
        convert_chrono(root / "gpu-csv", out=tmp_path / f"top{phi:.3f}", profile=prof)
        a = _arrays(tmp_path / f"top{phi:.3f}")
        drop = -float(np.nansum(a["delta_h"][0])) * 0.2 * 0.2
        assert drop == pytest.approx(removed * (2 * R) ** 3, rel=0.02)
        assert float(a["volume"][0]) == pytest.approx(removed * 4.0 / 3.0 * math.pi * R**3 / phi, rel=1e-5)
        assert np.nanmax(a["height"][0]) == pytest.approx(1.2, abs=1e-6)  # the lattice's top, z + r


def test_an_unknown_map_surface_is_one_clear_error(runs, tmp_path):
    root, _ = runs
    prof = _profile(tmp_path / "p.yaml", heightmap__surface="lidar")
    expected = r"heightmap.surface: unknown value 'lidar' \(one of bank_volume, top\)"
    with pytest.raises(InputError, match=expected):
        convert_chrono(root / "gpu-csv", out=tmp_path / "s", profile=prof)
    assert not (tmp_path / "s").exists()


def test_centimetres_and_y_up_read_like_metres_and_z_up(runs, tmp_path):
    # File x, y, z of a y-up scene are world x, z, -y; lengths in centimetres.
    write_run(tmp_path / "cm", air_pass=False, scale=100.0,
              to_file=lambda p: 100.0 * np.stack([p[:, 0], p[:, 2], -p[:, 1]], axis=1))
    write_run(tmp_path / "m", air_pass=False)
    # One fixed window: a window from the particles' extent may differ by a cell where a rounded
    # extent falls on a cell edge.
    window = {"bounds_m": [-1.0, -5.0, 12.0, 5.0]}
    cm = _profile(tmp_path / "cm.yaml", particles={"radius": 100 * R}, units={"length": "cm"}, up_axis="y",
                  heightmap=window)
    convert_chrono(tmp_path / "cm" / "gpu-csv", out=tmp_path / "s_cm", profile=cm)
    convert_chrono(tmp_path / "m" / "gpu-csv", out=tmp_path / "s_m",
                   profile=_profile(tmp_path / "m.yaml", heightmap=window))
    a, b = _arrays(tmp_path / "s_cm"), _arrays(tmp_path / "s_m")
    # Heading pi and -pi are one heading (the sign of a rounding error picks one).
    for arrays in (a, b):
        arrays["roi_pose"][:, 2] = np.cos(arrays["roi_pose"][:, 2])
    for key in a:
        np.testing.assert_allclose(a[key], b[key], atol=1e-4, err_msg=key)


def _copy(runs, tmp_path, fmt="gpu-csv"):
    dst = tmp_path / "run"
    shutil.copytree(runs[0] / fmt, dst)
    return dst


def _one_line_error(run, tmp_path, profile=None, match=""):
    with pytest.raises(InputError, match=match) as err:
        convert_chrono(run, out=tmp_path / "store", profile=profile or _profile(tmp_path / "p.yaml"))
    assert "\n" not in str(err.value)
    assert not (tmp_path / "store").exists()
    return str(err.value)


def test_renamed_column_is_one_error(runs, tmp_path):
    run = _copy(runs, tmp_path)
    f = run / "step000000.csv"
    f.write_text(f.read_text().replace("x,y,z,absv", "x,y,height,absv", 1))
    msg = _one_line_error(run, tmp_path, match="missing column 'z'")
    assert "step000000.csv" in msg


def test_mixed_headers_are_one_error(runs, tmp_path):
    run = _copy(runs, tmp_path)
    f = run / "step000012.csv"
    data = np.loadtxt(f, delimiter=",", skiprows=1)
    np.savetxt(f, data[:, :3], fmt="%.9g", delimiter=",", header="x,y,z", comments="")
    msg = _one_line_error(run, tmp_path, match="mixed headers")
    assert "step000012.csv" in msg


def test_frame_gap_is_one_error(runs, tmp_path):
    run = _copy(runs, tmp_path)
    (run / "step000007.csv").unlink()
    msg = _one_line_error(run, tmp_path, match="frame gap")
    assert "7..7" in msg


def test_tool_mesh_without_cells_is_one_error(runs, tmp_path):
    run = _copy(runs, tmp_path)
    f = run / "step000003_mesh.vtk"
    text = f.read_text()
    f.write_text(text[: text.index("CELLS")] + "CELLS 0 0\nCELL_TYPES 0\n")
    msg = _one_line_error(run, tmp_path, match="no cells")
    assert "step000003_mesh.vtk" in msg


def test_unknown_unit_is_one_error(tmp_path):
    path = _profile(tmp_path / "p.yaml", units={"length": "inch"})
    with pytest.raises(InputError, match="unknown length unit 'inch'") as err:
        load_profile(path)
    assert str(path) in str(err.value)


def test_cli_prints_the_error_on_one_line(runs, tmp_path, capsys):
    from wam.cli.main import main

    run = _copy(runs, tmp_path)
    (run / "step000020.csv").unlink()
    code = main(["convert", "chrono", str(run), "--out", str(tmp_path / "s"), "--profile",
                 str(_profile(tmp_path / "p.yaml"))])
    err = capsys.readouterr().err.strip()
    assert code != 0 and "frame gap" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "s").exists()


def test_a_tilt_during_the_cut_is_cut_and_the_curl_is_the_spell_that_turns_most():
    from wam.adapters.chrono.events import label_phases
    from wam.geometry.trajectory import PHASE_APPROACH, PHASE_CURL, PHASE_CUT, PHASE_LIFT

    profile = load_profile()
    t = np.arange(60) * 0.1
    lip = np.zeros((60, 3))
    lip[:, 0] = np.minimum(t, 3.0)  # drives in, then stands while it curls and lifts
    lip[10:, 2] = -0.3  # under the flat surface (z = 0) from frame 10: the cut
    pitch = np.zeros(60)
    pitch[20:22] = -math.radians(2.0)  # a small nose-up wobble in the cut, and back
    curl = np.linspace(0.0, -math.radians(50.0), 16)
    pitch[30:46] = curl
    pitch[46:] = curl[-1]
    lip[46:, 2] = -0.3 + 0.15 * (t[46:] - t[45]) * 10  # the lift
    phase, reason = label_phases(lip, pitch, t, lambda xy: np.zeros(len(xy)), profile)
    assert reason == "" and phase is not None
    assert (phase[:10] == PHASE_APPROACH).all()
    assert (phase[10:30] == PHASE_CUT).all()  # the wobble stays in the cut
    assert (phase[30:45] == PHASE_CURL).all() and (phase[47:] == PHASE_LIFT).all()
