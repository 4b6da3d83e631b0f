"""The MJCF loader model puts the cutting edge where hand-computed linkage geometry says."""

from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.geometry.linkage import LoaderDims, LoaderKinematics


def _hand(d: LoaderDims, boom, bucket):
    # Planar linkage in the x-z plane of base_link: pin on a circle about the pivot, lip offset
    # rotated by the bucket's absolute angle boom + bucket (positive raises).
    pin = np.array(
        [d.boom_pivot_x_m + d.boom_length_m * np.cos(boom), d.boom_pivot_z_m + d.boom_length_m * np.sin(boom)]
    )
    th = boom + bucket
    lip = pin + np.array(
        [d.lip_x_m * np.cos(th) - d.lip_z_m * np.sin(th), d.lip_x_m * np.sin(th) + d.lip_z_m * np.cos(th)]
    )
    return pin, lip


@pytest.mark.parametrize(("boom_deg", "bucket_deg"), [(0, 0), (-37, 37), (-20, 55), (30, 70), (10, -20)])
def test_cutting_edge_matches_hand_geometry(boom_deg, bucket_deg):
    kin = LoaderKinematics()
    d = kin.dims
    boom, bucket = np.deg2rad(boom_deg), np.deg2rad(bucket_deg)
    fk = kin.forward(np.array([boom]), np.array([bucket]))
    pin, lip = _hand(d, boom, bucket)
    np.testing.assert_allclose(fk["pin"][0][[0, 2]], pin, atol=1e-9)
    np.testing.assert_allclose(fk["lip"][0], [lip[0], 0.0, lip[1]], atol=1e-9)
    # The edge corners sit half the width either side of the lip, the pitch is -(boom + bucket).
    np.testing.assert_allclose(fk["lip_left"][0], [lip[0], 0.5 * d.bucket_width_m, lip[1]], atol=1e-9)
    np.testing.assert_allclose(fk["lip_right"][0], [lip[0], -0.5 * d.bucket_width_m, lip[1]], atol=1e-9)
    np.testing.assert_allclose(fk["pitch"][0], -(boom + bucket), atol=1e-9)


def test_default_dims_are_a_5t_loader():
    d = LoaderDims.default()
    kin = LoaderKinematics(d)
    # Level bucket on the ground (lip 0.8 m below the rear-axle centre) is within the boom's range,
    # and the boom at its upper limit puts the hinge pin about 4.2 m above the ground (5 t class).
    lo, hi = kin.model.jnt_range[0]
    ik = kin.inverse(np.array([0.0]), np.array([-0.8]), np.array([0.0]))
    assert lo < ik["boom"][0] < 0 and 5.0 < ik["reach_m"][0] < 7.0
    top = kin.forward(np.array([hi]), np.array([0.0]))["pin"][0, 2] + 0.8
    assert 3.9 < top < 4.5


def test_overrides_move_the_edge_and_inverse_round_trips(rng):
    kin = LoaderKinematics.from_profile({"boom_length_m": 3.6, "lip_x_m": 1.5})
    assert kin.dims.boom_length_m == 3.6
    boom, bucket = rng.uniform(-0.7, 0.6, 20), rng.uniform(-0.3, 1.2, 20)
    fk = kin.forward(boom, bucket)
    _, lip = _hand(kin.dims, boom, bucket)
    np.testing.assert_allclose(fk["lip"][:, [0, 2]], lip.T, atol=1e-9)
    ik = kin.inverse(fk["lip"][:, 0], fk["lip"][:, 2], fk["pitch"])
    np.testing.assert_allclose(ik["boom"], boom, atol=1e-9)
    np.testing.assert_allclose(ik["bucket"], bucket, atol=1e-9)
    np.testing.assert_allclose(ik["base_shift_m"], 0.0, atol=1e-9)


def test_bad_overrides():
    with pytest.raises(InputError, match=r"kinematics\.boom_lenght_m is not a loader dimension"):
        LoaderKinematics.from_profile({"boom_lenght_m": 3.0})
    with pytest.raises(InputError, match=r"boom_length_m = 40\.0 m"):
        LoaderKinematics.from_profile({"boom_length_m": 40.0})
