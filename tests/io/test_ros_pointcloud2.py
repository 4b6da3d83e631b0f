"""PointCloud2 decoding honours fields, offsets, datatypes, point_step, row_step and endianness."""

from __future__ import annotations

import struct
from types import SimpleNamespace

import numpy as np
import pytest

from wam.errors import InputError
from wam.io.ros.pointcloud2 import make_pointcloud2, read_points


def _field(name, offset, datatype, count=1):
    return SimpleNamespace(name=name, offset=offset, datatype=datatype, count=count)


def test_hand_packed_big_endian_with_padding_and_extra_fields():
    # Layout a driver might use: intensity first, a uint16 ring, padding, then x, y, z as float64, then
    # a float32 "t"; point_step 40 (4 bytes of tail padding), 3 points per row, 6 bytes of row padding.
    pts = [
        (1.5, -2.25, 3.125),
        (4.0, 5.5, -6.75),
        (np.nan, 0.0, 1.0),
        (7.0, 8.0, 9.0),
        (-1.0, -2.0, -3.0),
        (0.5, 0.25, 0.125),
    ]
    rows = []
    for r in range(2):
        row = b""
        for c in range(3):
            x, y, z = pts[3 * r + c]
            row += struct.pack(">fH2xddd", 10.0 * c, r, x, y, z) + struct.pack(">f", 0.01) + b"\xaa" * 4
        rows.append(row + b"\xee" * 6)
    msg = SimpleNamespace(
        height=2,
        width=3,
        point_step=40,
        row_step=3 * 40 + 6,
        is_bigendian=True,
        fields=[
            _field("intensity", 0, 7),
            _field("ring", 4, 4),
            _field("x", 8, 8),
            _field("y", 16, 8),
            _field("z", 24, 8),
            _field("t", 32, 7),
        ],
        data=np.frombuffer(b"".join(rows), dtype=np.uint8),
    )
    got = read_points(msg)
    want = np.array([p for p in pts if np.isfinite(p).all()])
    np.testing.assert_array_equal(got, want)
    ring_int = read_points(msg, ("ring", "intensity"), skip_nans=False)
    np.testing.assert_array_equal(ring_int[:, 0], [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(ring_int[:, 1], [0, 10, 20, 0, 10, 20])
    assert read_points(msg, skip_nans=False).shape == (6, 3)


@pytest.mark.parametrize("big_endian", [False, True])
def test_encode_decode_mixed_types(rng, big_endian):
    n = 24
    cols = {
        "ring": np.arange(n, dtype=np.uint16),
        "x": rng.normal(size=n).astype(np.float32),
        "flag": (np.arange(n) % 2).astype(np.int8),
        "y": rng.normal(size=n),  # float64
        "z": rng.normal(size=n).astype(np.float32),
        "t": rng.integers(0, 2**31, n).astype(np.uint32),
    }
    msg = make_pointcloud2(
        cols, frame_id="f", stamp_ns=1, height=4, big_endian=big_endian, point_step=40, row_padding=3
    )
    assert msg.point_step == 40 and msg.row_step == 6 * 40 + 3 and msg.is_bigendian == big_endian
    got = read_points(msg, ("x", "y", "z", "t", "flag"))
    np.testing.assert_array_equal(got[:, 0], cols["x"])
    np.testing.assert_array_equal(got[:, 1], cols["y"])
    np.testing.assert_array_equal(got[:, 3], cols["t"])
    np.testing.assert_array_equal(got[:, 4], cols["flag"])


def test_bad_clouds():
    msg = make_pointcloud2(
        {"x": np.ones(4, np.float32), "y": np.ones(4, np.float32)}, frame_id="f", stamp_ns=0
    )
    with pytest.raises(InputError, match=r"lacks field.*z.*has x, y"):
        read_points(msg, source="bag b: topic /t at t=1.000 s: ")
    full = make_pointcloud2({c: np.ones(4, np.float32) for c in "xyz"}, frame_id="f", stamp_ns=0)
    full.data = full.data[:-5]
    with pytest.raises(InputError, match="truncated"):
        read_points(full)
    empty = make_pointcloud2({c: np.zeros(0, np.float32) for c in "xyz"}, frame_id="f", stamp_ns=0)
    assert read_points(empty).shape == (0, 3)
    nan = make_pointcloud2({c: np.full(5, np.nan, np.float32) for c in "xyz"}, frame_id="f", stamp_ns=0)
    assert read_points(nan).shape == (0, 3) and not nan.is_dense
