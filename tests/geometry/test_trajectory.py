"""BucketTrajectory: resampling, validation, frame changes."""

from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.geometry.roi import RoiFrame
from wam.geometry.trajectory import BucketTrajectory


def _line(n=5, length=2.0, heading=0.0):
    x = np.linspace(0.0, length, n)
    return BucketTrajectory(np.linspace(0, 4, n), np.c_[x, np.zeros(n), -0.1 * x], heading, 0.1, 0.0,
                            np.r_[np.zeros(n // 2), np.ones(n - n // 2)])


def test_resampled_frames_are_at_most_the_spacing_apart_and_keep_the_originals():
    tr = _line()
    r = tr.resampled(spacing_m=0.1)
    step = np.linalg.norm(np.diff(r.lip_xyz, axis=0), axis=1)
    assert step.max() <= 0.1 + 1e-12
    # 4 segments of 0.5 m (plus 0.05 m of z) each split into ceil(0.5025 / 0.1) = 6 parts.
    seg = np.hypot(0.5, 0.05)
    assert len(r) == 4 * int(np.ceil(seg / 0.1)) + 1
    for p in tr.lip_xyz:
        assert np.min(np.linalg.norm(r.lip_xyz - p, axis=1)) < 1e-12
    assert np.all(np.diff(r.t_s) > 0)
    assert np.allclose(r.lip_xyz[:, 2], -0.1 * r.lip_xyz[:, 0])  # linear interpolation
    assert r.phase.dtype == np.uint8 and set(np.unique(r.phase)) == {0, 1}


def test_exact_multiples_are_not_oversplit():
    tr = BucketTrajectory([0, 1], [[0, 0, 0], [0.3, 0, 0]], 0, 0, 0, [0, 0])
    assert len(tr.resampled(spacing_m=0.1)) == 4


def test_heading_interpolates_across_the_wrap():
    tr = BucketTrajectory([0, 1], [[0, 0, 0], [1, 0, 0]], [np.pi - 0.1, -np.pi + 0.1], 0, 0, [0, 0])
    r = tr.resampled(spacing_m=0.1)
    mid = r.heading_rad[len(r) // 2]
    assert np.cos(mid) == pytest.approx(-1.0, abs=1e-12)  # through pi, not through 0


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("lip_xyz", np.array([[0, 0, 0], [np.nan, 0, 0]]), "lip_xyz is not finite at frames \\[1\\]"),
        ("t_s", np.array([1.0, 0.5]), "time goes backwards at frame 1"),
        ("pitch_rad", np.array([0.0, 0.0, 0.0]), "pitch_rad must have shape \\(2,\\)"),
        ("phase", np.array([0, 7]), "phase must be in 0..3"),
    ],
)
def test_validate_names_the_problem(field, value, match):
    tr = BucketTrajectory([0, 1], [[0, 0, 0], [1, 0, 0]], 0, 0, 0, [0, 1], source="log.mcap event 3")
    setattr(tr, field, value)
    with pytest.raises(InputError, match=match) as err:
        tr.validate()
    assert "log.mcap event 3" in str(err.value)


def test_transformed_round_trips_through_the_frame():
    tr = _line(heading=0.3)
    frame = RoiFrame(5.0, -2.0, 2.5)
    local = tr.transformed(frame)
    assert np.allclose(frame.to_world(local.lip_xyz[:, :2]), tr.lip_xyz[:, :2])
    assert np.allclose(local.heading_rad, 0.3 - 2.5)
    assert np.array_equal(local.lip_xyz[:, 2], tr.lip_xyz[:, 2])
    assert local.path_length_m() == pytest.approx(tr.path_length_m())
