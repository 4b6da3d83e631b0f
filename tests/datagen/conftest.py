"""Fixtures shared by the datagen tests."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wam.geometry.grid import HeightGrid


@pytest.fixture
def bench_face():
    """A 3 m bench, 4.4 m wide at 0.2 m cells, with a 34-degree face towards +x; returns the grid and
    an anchor 0.5 m behind the face's toe, centred across it."""
    height, res, back, repose, width = 3.0, 0.2, 2.0, 34.0, 4.4
    face_x = back + height / math.tan(math.radians(repose))
    nx, ny = round((face_x + 0.4) / res), round(width / res)
    xs = (np.arange(nx) + 0.5) * res
    z = np.clip(math.tan(math.radians(repose)) * (face_x - xs), 0.0, height)[:, None] * np.ones((1, ny))
    return HeightGrid(z, 0.0, 0.0, res), np.array([face_x - 0.5, 0.5 * width])
