"""Log profiles: defaults, overrides, and typos that fail instead of falling back."""

from __future__ import annotations

import pytest

from wam.adapters.field.profile import load_profile
from wam.errors import InputError


def test_default_profile():
    p = load_profile()
    assert [lidar.frame for lidar in p.lidars] == ["lidar_front", "lidar_left", "lidar_right"]
    assert p.pose_topic == "/rtk/odom" and p.heightmap.resolution_m == 0.2 and p.roi == "roi10"


def test_user_profile_overrides_a_subset(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(
        "topics:\n  pose: /gnss/pose\n  lidars: [{topic: /os/points, frame: os}]\n"
        "segmentation: {dwell_s: 1.5}\nkinematics: {boom_length_m: 3.4}\n"
    )
    p = load_profile(f)
    assert p.pose_topic == "/gnss/pose" and p.joints_topic == "/loader/joint_states"
    assert [lidar.topic for lidar in p.lidars] == ["/os/points"]
    assert p.segmentation.dwell_s == 1.5 and p.segmentation.move_speed_mps == 0.15
    assert p.kinematics == {"boom_length_m": 3.4}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("topic: {pose: /x}\n", "unknown key 'topic'"),
        ("segmentation: {dwel_s: 1}\n", "unknown key 'segmentation.dwel_s'"),
        ("heightmap: {min_points: 0}\n", "min_points must be an integer >= 1"),
        ("segmentation: {dwell_s: fast}\n", "segmentation.dwell_s must be a finite number"),
        ("[1, 2]\n", "expected a mapping"),
        # Unit mistakes: cm for m, rad for deg, ms for s.
        ("heightmap: {resolution_m: 20}\n", r"heightmap.resolution_m: 20 m is outside .*0.01..2 m"),
        ("tau_h_m: 5\n", r"tau_h_m: 5 m is outside the plausible range"),
        ("segmentation: {boom_low_deg: -0.35}\n", r"segmentation.boom_low_deg: -0.35 deg is outside"),
        ("segmentation: {dwell_s: 600}\n", r"segmentation.dwell_s: 600 s is outside .*0.1..30 s"),
        ("pose_frames: {gnss: [0.5, 3]}\n", r"pose_frames.gnss must be a lever arm \[x, y, z\] in m"),
    ],
)
def test_bad_profiles(tmp_path, text, match):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        load_profile(f)
    assert str(f) in str(err.value) and "\n" not in str(err.value)
