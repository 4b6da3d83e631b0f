"""`convert field-logs` on a simulated loader log: recovery of the truth, and every bad input.

One small simulated log (MinSlope pile, three loading events) is generated per module; each bad
input is made by rewriting that bag message by message, so the converter meets real rosbags files.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from wam.adapters.field.convert import convert_field_logs
from wam.adapters.field.profile import load_profile
from wam.datagen.field_sim.log import simulate_field_log, truth_path
from wam.datagen.field_sim.minslope_source import MinSlopeScoops
from wam.datagen.field_sim.recovery import recovery_metrics
from wam.errors import InputError, StoreError
from wam.geometry.linkage import LoaderKinematics
from wam.io.ros.bag import BagReader, BagWriter, stamp_ns, time_msg
from wam.schemas.store import SampleStore
from wam.schemas.validate import validate_store

EVENTS = 3


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    bag = tmp_path_factory.mktemp("field") / "sim"
    simulate_field_log(bag, MinSlopeScoops(seed=5), events=EVENTS, seed=11, progress=False)
    return bag


@pytest.fixture(scope="module")
def converted(sim_log, tmp_path_factory):
    store = tmp_path_factory.mktemp("store") / "field.zarr"
    report = convert_field_logs([sim_log], out=store, progress=False)
    return store, report


def rewrite(src, dst, edit=None, *, storage="mcap"):
    """Copy a bag message by message; ``edit(topic, t_ns, msg)`` returns a list of (topic, t_ns, msg)."""
    with BagReader(src) as bag, BagWriter(dst, storage=storage) as out:
        for topic, t_ns, data in bag.raw(bag.topics):
            msg = bag.decode(topic, t_ns, data)
            for item in edit(topic, t_ns, msg) if edit else [(topic, t_ns, msg)]:
                out.write(*item)
    return dst


def truth(sim_log):
    return np.load(truth_path(sim_log))


def test_recovers_truth(sim_log, converted):
    store, report = converted
    assert len(report.converted) == EVENTS and not report.skipped
    assert validate_store(store) == []
    m = recovery_metrics(sim_log, store)
    assert m["matched"] == EVENTS
    assert m["pre_mae_m"] <= 0.05 and m["post_mae_m"] <= 0.05
    assert m["valid_cells_per_event"] > 500  # a 10 m ROI has 2,500 cells; occlusion hides the rest
    # The stored volume is the logged label, whose error against the truth is the label noise.
    t = truth(sim_log)
    st = SampleStore.open(store)
    vol, ok = st.read("volume"), st.read("volume_valid")
    for k, e in enumerate(report.converted):
        label = t["label_m3"][k]
        if np.isnan(label):
            assert ok[k] == 0
        else:
            assert ok[k] == 1 and vol[k] == pytest.approx(label, rel=1e-6)
            assert abs(vol[k] - t["volume_m3"][k]) <= 4.0 * t["label_sigma_m3"][k]
        assert e.episode == k
    # Event-disjoint: one episode per event.
    table = st.episodes_table()
    assert sorted(table["id"].tolist()) == list(range(EVENTS)) and (table["n_samples"] == 1).all()


def test_sqlite3_bag_converts_the_same(sim_log, converted, tmp_path):
    db = rewrite(sim_log, tmp_path / "sqlite", storage="sqlite3")
    store = tmp_path / "s.zarr"
    report = convert_field_logs([db], out=store, progress=False)
    ref = SampleStore.open(converted[0])
    st = SampleStore.open(store)
    assert len(report.converted) == EVENTS
    np.testing.assert_array_equal(st.read("height"), ref.read("height"))


ARRAYS = ("height", "volume", "action", "remaining_ratio")


def _same_store(a, b):
    sa, sb = SampleStore.open(a), SampleStore.open(b)
    assert len(sa) == len(sb)
    for name in ARRAYS:
        np.testing.assert_array_equal(sa.read(name), sb.read(name))
    np.testing.assert_array_equal(sa.episodes_table()["id"], sb.episodes_table()["id"])


def test_events_built_on_two_threads_give_the_same_store(converted, sim_log, tmp_path):
    store = tmp_path / "w2.zarr"
    report = convert_field_logs([sim_log], out=store, progress=False, workers=2)
    assert [e.index for e in report.converted] == [e.index for e in converted[1].converted]
    _same_store(store, converted[0])
    with pytest.raises(InputError, match="workers must be an integer >= 1"):
        convert_field_logs([sim_log], out=tmp_path / "w0.zarr", progress=False, workers=0)


def test_rerun_of_a_complete_conversion_keeps_it(converted, sim_log, tmp_path):
    store = tmp_path / "field.zarr"
    shutil.copytree(converted[0], store)
    report = convert_field_logs([sim_log], out=store, progress=False)
    assert [e.status for e in report.records] == ["converted"] * EVENTS
    assert all("earlier run" in e.reason for e in report.records)
    _same_store(store, converted[0])
    assert validate_store(store) == []


def test_a_store_of_other_bags_or_another_kind_is_refused(converted, sim_log, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(sim_log, other)
    with pytest.raises(StoreError, match="cannot resume: converted from bags"):
        convert_field_logs([other], out=converted[0], progress=False)
    with pytest.raises(StoreError, match="cannot resume"):
        convert_field_logs([sim_log], out=converted[0], progress=False, profile=load_profile(
            None, overrides={"tau_h_m": 0.06}))
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="not a sample store"):
        convert_field_logs([sim_log], out=tmp_path / "file", progress=False)
    assert validate_store(converted[0]) == []


def test_killed_conversion_resumes(converted, sim_log, tmp_path):
    """SIGKILL as soon as the store appears, then the same command: the store of an uninterrupted run."""
    import os
    import signal
    import subprocess
    import sys
    import time

    store = tmp_path / "field.zarr"
    code = (f"from wam.adapters.field.convert import convert_field_logs; "
            f"convert_field_logs([{str(sim_log)!r}], out={str(store)!r}, progress=False)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    deadline = time.monotonic() + 120
    while not (store / "zarr.json").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, "the conversion ended before it could be killed"
    assert (store / "zarr.json").exists()
    report = convert_field_logs([sim_log], out=store, progress=False, report_path=tmp_path / "new" / "r.json")
    assert len(report.converted) == EVENTS and (tmp_path / "new" / "r.json").is_file()
    _same_store(store, converted[0])
    assert validate_store(store) == []


# Easting and northing of a UTM-sized site [m].
UTM_SHIFT = np.array([512_300.0, 6_712_400.0])


@pytest.fixture(scope="module")
def utm_log(sim_log, tmp_path_factory):
    """The simulated log in UTM-sized coordinates, its truth shifted with it, and its conversion."""

    def edit(tp, t_ns, m):
        if tp == "/rtk/odom":
            m.pose.pose.position.x += UTM_SHIFT[0]
            m.pose.pose.position.y += UTM_SHIFT[1]
        return [(tp, t_ns, m)]

    root = tmp_path_factory.mktemp("utm")
    bag = rewrite(sim_log, root / "sim", edit)
    t = dict(truth(sim_log))
    t["x0_m"], t["y0_m"] = t["x0_m"] + UTM_SHIFT[0], t["y0_m"] + UTM_SHIFT[1]
    t["traj_lip"] = t["traj_lip"] + np.array([*UTM_SHIFT, 0.0])
    np.savez_compressed(truth_path(bag), **t)
    store = root / "utm.zarr"
    convert_field_logs([bag], out=store, progress=False)
    return bag, store


def test_utm_coordinates_keep_the_roi_pose_to_the_millimetre(converted, utm_log):
    """roi_pose is relative to a float64 world origin in the store's provenance, so origin + roi_pose
    is the same place as in the log without the shift."""
    ref, st = SampleStore.open(converted[0]), SampleStore.open(utm_log[1])
    origin = np.asarray(st.provenance.get("world_origin_m", [0.0, 0.0])[:2], dtype=np.float64)
    where = origin + st.read("roi_pose")[:, :2].astype(np.float64) - UTM_SHIFT
    ref_origin = np.asarray(ref.provenance.get("world_origin_m", [0.0, 0.0])[:2], dtype=np.float64)
    where_ref = ref_origin + ref.read("roi_pose")[:, :2].astype(np.float64)
    np.testing.assert_allclose(where, where_ref, atol=1e-3)
    assert np.all(np.abs(origin - UTM_SHIFT) < 1_000.0) and np.array_equal(ref_origin, [0.0, 0.0])
    np.testing.assert_allclose(st.read("roi_pose")[:, 2], ref.read("roi_pose")[:, 2], atol=1e-5)
    np.testing.assert_allclose(st.read("height"), ref.read("height"), atol=1e-4)


def test_recovery_of_a_utm_log_is_that_of_the_same_log_unshifted(sim_log, converted, utm_log):
    shifted, ref = recovery_metrics(*utm_log), recovery_metrics(sim_log, converted[0])
    assert shifted["matched"] == ref["matched"] == EVENTS
    assert shifted["valid_cells_per_event"] == ref["valid_cells_per_event"] > 500
    for key in ("pre_mae_m", "pre_p95_m", "post_mae_m"):
        assert shifted[key] == pytest.approx(ref[key], abs=2e-4), key
    assert shifted["volume_mae_m3"] == pytest.approx(ref["volume_mae_m3"], abs=1e-6)


def test_report_path_that_is_a_directory_fails_before_converting(sim_log, tmp_path):
    (tmp_path / "rep").mkdir()
    with pytest.raises(InputError, match="is a directory"):
        convert_field_logs([sim_log], out=tmp_path / "s.zarr", progress=False, report_path=tmp_path / "rep")
    assert not (tmp_path / "s.zarr").exists()


def _fails(bags, tmp_path, match, profile=None):
    out = tmp_path / "out.zarr"
    with pytest.raises(InputError, match=match) as err:
        convert_field_logs(bags, out=out, profile=profile, progress=False)
    assert not out.exists(), "a failed conversion left a store behind"
    return str(err.value)


def test_missing_topic(sim_log, tmp_path):
    bag = rewrite(sim_log, tmp_path / "b", lambda tp, t, m: [] if tp == "/rtk/odom" else [(tp, t, m)])
    msg = _fails([bag], tmp_path, "topic /rtk/odom is missing")
    assert str(bag) in msg and "/lidar/front/points [sensor_msgs/msg/PointCloud2]" in msg


def test_wrong_message_type(sim_log, tmp_path):
    def edit(tp, t, m):
        if tp == "/rtk/odom":
            return [("/rtk/odom", t, _float(m.pose.pose.position.x))]
        return [(tp, t, m)]

    bag = rewrite(sim_log, tmp_path / "b", edit)
    _fails([bag], tmp_path, r"topic /rtk/odom has type std_msgs/msg/Float64, expected nav_msgs/msg/Odometry")


def _float(v):
    from wam.io.ros.bag import typestore

    return typestore().types["std_msgs/msg/Float64"](data=float(v))


def _cut_at(sim_log, tmp_path, t_s: float):
    """The log cut (as a killed recorder leaves it) in the middle of the first chunk after ``t_s``."""
    from rosbags.rosbag2.storage_mcap import McapReader

    (data,) = sim_log.glob("*.mcap")
    index = McapReader(data)
    index.open()
    chunk = next(c for c in index.chunks if c.message_start_time * 1e-9 > t_s)
    index.close()
    bag = tmp_path / "cut"
    shutil.copytree(sim_log, bag)
    (bag / data.name).write_bytes(data.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length // 2])
    return bag, bag / data.name


def test_truncated_bag_is_refused_and_names_salvage(sim_log, tmp_path):
    bag, mcap = _cut_at(sim_log, tmp_path, truth(sim_log)["t_post1"][0])
    msg = _fails([bag], tmp_path, f"bag {bag}")
    assert str(mcap) in msg and "--salvage" in msg and "\n" not in msg


def test_truncated_bag_salvaged_converts_the_complete_events(sim_log, converted, tmp_path):
    """Cut in the last event's retreat: the events before it convert exactly as from the whole bag."""
    bag, mcap = _cut_at(sim_log, tmp_path, truth(sim_log)["t_post1"][-1] - 3.0)
    store = tmp_path / "s.zarr"
    report = convert_field_logs([bag], out=store, progress=False, salvage=True,
                                report_path=tmp_path / "r.json")
    assert validate_store(store) == []
    assert [e.index for e in report.converted] == list(range(EVENTS - 1))
    ref, st = SampleStore.open(converted[0]), SampleStore.open(store)
    for name in ARRAYS:
        np.testing.assert_array_equal(st.read(name), ref.read(name)[: EVENTS - 1])
    # The event the cut runs through is never converted from part of its scans; the report says so.
    (line,) = report.salvaged
    assert str(mcap) in line and "dropped the last" in line and "chunk record" in line
    assert any("the bag is cut at t=" in e.reason for e in report.skipped), [e.reason for e in report.records]
    assert json.loads((tmp_path / "r.json").read_text())["salvaged"] == [line]
    assert f"salvaged {line}" in report.summary()


def test_joint_angles_in_degrees_are_refused(sim_log, tmp_path):
    def edit(tp, t_ns, m):
        if tp == "/loader/joint_states":
            m.position = np.rad2deg(np.asarray(m.position, dtype=np.float64))
        return [(tp, t_ns, m)]

    bag = rewrite(sim_log, tmp_path / "b", edit)
    msg = _fails([bag], tmp_path, r"topic /loader/joint_states: joint '(boom|bucket)' reads .* outside the "
                                  r"loader model's range .*degrees")
    assert str(bag) in msg and "\n" not in msg


def test_a_boom_angle_past_the_models_stop_is_refused(sim_log, tmp_path):
    stop = LoaderKinematics.from_profile({}, source="test").joint_range_rad("boom")[1]
    with BagReader(sim_log) as b:
        joints = b.messages("/loader/joint_states", ("sensor_msgs/msg/JointState",))
        booms = [m.position[0] for _, m in joints]
    assert max(booms) < stop  # the simulated loader keeps inside it
    hit = []

    def edit(tp, t_ns, m):
        if tp == "/loader/joint_states" and not hit:
            m.position = np.array([stop + 0.05, m.position[1]])
            hit.append(t_ns)
        return [(tp, t_ns, m)]

    bag = rewrite(sim_log, tmp_path / "b", edit)
    msg = _fails([bag], tmp_path, rf"joint 'boom' reads {stop + 0.05:.3f} rad .* outside the loader model's "
                                  rf"range \[-1.20, {stop:.2f}\] rad")
    assert str(bag) in msg


def test_time_going_backwards(sim_log, tmp_path):
    t = truth(sim_log)
    when = float(t["t_scoop0"][1]) + 2.0

    def edit(tp, t_ns, m):
        if tp == "/rtk/odom" and abs(t_ns * 1e-9 - when) < 0.026:
            m.header.stamp = time_msg(t_ns - 400_000_000)
        return [(tp, t_ns, m)]

    bag = rewrite(sim_log, tmp_path / "b", edit)
    msg = _fails([bag], tmp_path, "topic /rtk/odom: time goes backwards at t=")
    assert str(bag) in msg


def test_calibration_that_does_not_fit(sim_log, tmp_path):
    calib = tmp_path / "calib.yaml"
    # lidar_left mounted 0.5 m higher than it is: its ground sits 0.5 m above the other LiDARs'.
    calib.write_text(
        "frames:\n"
        "  lidar_front: {xyz: [1.30, 0.0, 2.55], rpy_deg: [0, 8, 0]}\n"
        "  lidar_left: {xyz: [1.00, 0.85, 2.95], rpy_deg: [0, 8, 55]}\n"
        "  lidar_right: {xyz: [1.00, -0.85, 2.45], rpy_deg: [0, 8, -55]}\n"
    )
    profile = load_profile(overrides={"calibration": str(calib)})
    msg = _fails([sim_log], tmp_path, "calibration of lidar_left does not fit", profile=profile)
    assert "+0.5" in msg or "+0.4" in msg
    far = tmp_path / "far.yaml"
    far.write_text(
        "frames:\n  lidar_front: {xyz: [30, 0, 2], rpy_deg: [0, 0, 0]}\n"
        "  lidar_left: {xyz: [1, 1, 2]}\n  lidar_right: {xyz: [1, -1, 2]}\n"
    )
    _fails(
        [sim_log],
        tmp_path,
        "calibration of lidar_front does not fit: it puts the sensor 30.1 m",
        profile=load_profile(overrides={"calibration": str(far)}),
    )
    # A cloud in a frame the profile does not name.
    renamed = load_profile(
        overrides={"topics": {"lidars": [{"topic": "/lidar/front/points", "frame": "lidar_left"}]}}
    )
    _fails(
        [sim_log], tmp_path, "cloud is in frame 'lidar_front', the profile says 'lidar_left'", profile=renamed
    )


def test_per_event_problems_are_skipped_or_kept(sim_log, tmp_path):
    """Event 0: NaN post-scoop clouds (skipped); event 1: a pose gap (skipped); event 2: no label (kept)."""
    t = truth(sim_log)
    post0 = (float(t["t_scoop1"][0]), float(t["t_post1"][0]))
    gap1 = (float(t["t_scoop0"][1]) + 1.0, float(t["t_scoop0"][1]) + 2.5)
    lab2 = float(t["t_label"][2])

    def edit(tp, t_ns, m):
        s = t_ns * 1e-9
        if tp.startswith("/lidar/") and post0[0] < s <= post0[1]:
            m.data = np.frombuffer(np.full(m.data.size // 4, np.nan, np.float32).tobytes(), np.uint8)
        if tp == "/rtk/odom" and gap1[0] < s < gap1[1]:
            return []
        if tp == "/loader/scoop_volume" and abs(s - lab2) < 0.01:
            return []
        return [(tp, t_ns, m)]

    bag = rewrite(sim_log, tmp_path / "b", edit)
    out = tmp_path / "s.zarr"
    report = convert_field_logs([bag], out=out, progress=False, report_path=tmp_path / "r.json")
    by_index = {e.index: e for e in report.records}
    assert (
        by_index[0].status == "skipped"
        and "no LiDAR points in the post-scoop keyframes" in by_index[0].reason
    )
    assert "empty or all-NaN clouds: /lidar/" in by_index[0].reason
    assert by_index[1].status == "skipped" and "topic /rtk/odom: gap of 1.5" in by_index[1].reason
    assert str(bag) in by_index[1].reason
    assert by_index[2].status == "converted" and not by_index[2].volume_valid
    st = SampleStore.open(out)
    assert len(st) == 1 and st.read("volume_valid")[0] == 0 and st.read("volume")[0] == 0
    assert validate_store(out) == []
    assert (tmp_path / "r.json").read_text().count('"status": "skipped"') == 2
    # The alignment residual outside the sweep, before and after ICP, per converted event.
    converted = json.loads((tmp_path / "r.json").read_text())["events"][2]
    before, after = converted["icp_residual_before_m"], converted["icp_residual_after_m"]
    assert 0 < before < 0.2 and 0 < after < 0.2
    assert converted["icp_used"] == (after < 0.9 * before)


def test_event_that_never_penetrates_the_pile_is_skipped(sim_log, tmp_path):
    """Event 1 moves its boom and bucket as a scoop would, but 1.5 m higher (the RTK height raised
    through the scoop, the keyframe clouds unchanged): the lip never enters the pile, so no event."""
    t = truth(sim_log)
    lifted = (float(t["t_scoop0"][1]) + 0.05, float(t["t_scoop1"][1]))

    def edit(tp, t_ns, m):
        if tp == "/rtk/odom" and lifted[0] < t_ns * 1e-9 < lifted[1]:
            m.pose.pose.position.z += 1.5
        return [(tp, t_ns, m)]

    bag = rewrite(sim_log, tmp_path / "b", edit)
    report = convert_field_logs([bag], out=tmp_path / "s.zarr", progress=False)
    by_index = {e.index: e for e in report.records}
    assert by_index[1].status == "skipped" and "no penetration: the lip never goes" in by_index[1].reason
    assert by_index[0].status == by_index[2].status == "converted"


def test_nothing_convertible(sim_log, tmp_path):
    def edit(tp, t_ns, m):
        if tp.startswith("/lidar/"):
            m.data = np.frombuffer(np.full(m.data.size // 4, np.nan, np.float32).tobytes(), np.uint8)
        return [(tp, t_ns, m)]

    bag = rewrite(sim_log, tmp_path / "b", edit)
    _fails([bag], tmp_path, "no event could be converted.*no LiDAR points")


def test_label_csv_sidecar(sim_log, tmp_path):
    bag = rewrite(
        sim_log, tmp_path / "b", lambda tp, t, m: [] if tp == "/loader/scoop_volume" else [(tp, t, m)]
    )
    t = truth(sim_log)
    csv = tmp_path / "labels.csv"
    csv.write_text(
        "time_s,volume_m3\n"
        + "".join(
            f"{ts:.3f},{v:.4f}\n"
            for ts, v in zip(t["t_label"], np.nan_to_num(t["label_m3"], nan=2.0), strict=True)
        )
    )
    profile = load_profile(overrides={"topics": {"volume": None}, "labels_csv": "labels.csv"})
    report = convert_field_logs([bag], out=tmp_path / "s.zarr", profile=profile, progress=False)
    assert all(e.volume_valid for e in report.converted) and len(report.converted) == EVENTS
    bad = tmp_path / "bad"
    shutil.copytree(bag, bad)
    (tmp_path / "labels.csv").write_text("time_s,volume_m3\n1.0,lots\n")
    _fails([bad], tmp_path, r"labels .*labels.csv: line 2: not a number", profile=profile)


def test_stamps_are_header_times(sim_log):
    with BagReader(sim_log) as bag:
        ((_, m),) = list(bag.messages("/tf_static", ("tf2_msgs/msg/TFMessage",)))[:1]
        assert {tf.child_frame_id for tf in m.transforms} == {"lidar_front", "lidar_left", "lidar_right"}
        t, odom = next(iter(bag.messages("/rtk/odom", ("nav_msgs/msg/Odometry",))))
        assert stamp_ns(odom.header.stamp) == t


def test_pose_of_a_gnss_antenna_needs_its_lever_arm(converted, sim_log, tmp_path):
    """Odometry of a GNSS antenna 3 m above and 0.6 m ahead of the rear axle: refused without its lever
    arm; with it, the store of the base_link log."""
    from wam.geometry.rotation import quaternion_to_matrix

    arm = np.array([0.6, 0.2, 3.0])

    def edit(tp, t_ns, m):
        if tp == "/rtk/odom":
            o = m.pose.pose.orientation
            r = quaternion_to_matrix(np.array([[o.x, o.y, o.z, o.w]]))[0]
            p = m.pose.pose.position
            p.x, p.y, p.z = np.array([p.x, p.y, p.z]) + r @ arm
            m.child_frame_id = "gnss"
        return [(tp, t_ns, m)]

    bag = rewrite(sim_log, tmp_path / "gnss", edit)
    msg = _fails([bag], tmp_path, r"poses are of frame 'gnss' \(child_frame_id\), not 'base_link'")
    assert str(bag) in msg and "pose_frames" in msg
    store = tmp_path / "gnss.zarr"
    convert_field_logs([bag], out=store, progress=False,
                       profile=load_profile(None, overrides={"pose_frames": {"gnss": arm.tolist()}}))
    ref, st = SampleStore.open(converted[0]), SampleStore.open(store)
    np.testing.assert_allclose(st.read("roi_pose"), ref.read("roi_pose"), atol=1e-4)
    np.testing.assert_allclose(st.read("height"), ref.read("height"), atol=1e-3)


def test_keyframe_windows_use_header_stamps_not_receive_times(converted, sim_log, tmp_path):
    """Every cloud received 0.8 s after its stamp (a LiDAR driver's latency): the same scans are the
    keyframes, so the same store as the log without the lag."""
    bag = rewrite(sim_log, tmp_path / "lag",
                  lambda tp, t_ns, m: [(tp, t_ns + 800_000_000 if tp.startswith("/lidar/") else t_ns, m)])
    store = tmp_path / "lag.zarr"
    report = convert_field_logs([bag], out=store, progress=False)
    ref = converted[1]
    assert [(e.pre_points, e.post_points) for e in report.records] == [
        (e.pre_points, e.post_points) for e in ref.records]
    _same_store(store, converted[0])


class _StandingBetweenScoops:
    """MinSlope scoops, each moved (world, pile and path together) so that its approach starts where
    the previous retreat ended: the loader stands from one retreat to the next scoop, and the two
    events share one dwell (as happened to 25 of 1,000 events of `wam bench field --seed 11`)."""

    def __init__(self, *, seed: int):
        from wam.datagen.field_sim.motion import MotionOptions
        from wam.geometry.linkage import LoaderKinematics

        self.inner = MinSlopeScoops(seed=seed)
        self.kin = LoaderKinematics.from_profile({}, source="test")
        self.motion = MotionOptions()
        self.retreat_end = None

    def next_scoop(self):
        import dataclasses

        from wam.datagen.field_sim.log import Scoop
        from wam.datagen.field_sim.motion import retreat_states, scoop_states
        from wam.geometry.grid import HeightGrid

        s = self.inner.next_scoop()
        if self.retreat_end is not None:
            first = scoop_states(s.trajectory, self.kin, s.pre, 0.0, options=self.motion)
            dx, dy = self.retreat_end - first.base_xyz[0, :2]

            def moved(g):
                return HeightGrid(g.z, g.x0_m + dx, g.y0_m + dy, g.resolution_m)

            lip = s.trajectory.lip_xyz + np.array([dx, dy, 0.0])
            path = dataclasses.replace(s.trajectory, lip_xyz=lip)
            s = Scoop(moved(s.pre), moved(s.post), path, s.volume_m3)
        keys = scoop_states(s.trajectory, self.kin, s.pre, 0.0, options=self.motion)
        back = retreat_states(keys, 0.0, options=self.motion, terrain=s.post)
        self.retreat_end = back.base_xyz[-1, :2].copy()
        return s


def test_shared_dwell_between_scoops_gives_both_events_their_keyframes(tmp_path):
    bag = tmp_path / "standing"
    simulate_field_log(bag, _StandingBetweenScoops(seed=5), events=2, seed=11, progress=False)
    report = convert_field_logs([bag], out=tmp_path / "s.zarr", progress=False)
    events = [e for e in report.records if e.index >= 0]
    assert len(events) == 2
    # The post-scoop dwell of the first event is the pre-scoop dwell of the second: one dwell.
    assert events[1].t_start_s < events[0].t_end_s
    assert not report.skipped, report.summary()
    assert events[1].pre_points > 0
    m = recovery_metrics(bag, tmp_path / "s.zarr")
    assert m["matched"] == 2
    assert m["pre_mae_m"] <= 0.05


@pytest.mark.slow
def test_continuous_log_converts_like_a_keyframe_log(tmp_path):
    """Clouds at 2 Hz all the time: only the windows' chunks are read, the truth is still recovered."""
    from wam.datagen.field_sim.log import FieldSimOptions

    bag = simulate_field_log(tmp_path / "cont", MinSlopeScoops(seed=5), events=EVENTS, seed=11,
                             progress=False, options=FieldSimOptions(cloud_rate_hz=2.0))
    with BagReader(bag) as reader:
        clouds = sum(1 for _ in reader.raw(["/lidar/front/points"]))
    assert clouds > 4 * EVENTS * 8, "the log should hold clouds between the keyframes (8 per event)"
    store = tmp_path / "s.zarr"
    report = convert_field_logs([bag], out=store, progress=False, workers=2)
    assert len(report.converted) == EVENTS and validate_store(store) == []
    m = recovery_metrics(bag, store)
    assert m["pre_mae_m"] <= 0.05 and m["post_mae_m"] <= 0.05
