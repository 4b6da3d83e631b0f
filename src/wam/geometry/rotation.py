"""Rotations: one convention for the whole package.

A rotation is ``Rz(heading) @ Ry(pitch) @ Rx(roll)`` (the ROS roll-pitch-yaw convention with
yaw = heading). :func:`rotation_matrices` is the only rotation matrix in wam; the quaternion
helpers convert to and from it for logs (ROS ``(x, y, z, w)`` order).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["matrix_to_rpy", "quaternion_from_rpy", "quaternion_to_matrix", "rotation_matrices"]


def rotation_matrices(heading_rad, pitch_rad, roll_rad) -> np.ndarray:
    """Body-to-world rotations ``Rz(heading) @ Ry(pitch) @ Rx(roll)``, shape ``(..., 3, 3)``.

    ``Ry(pitch)`` with positive pitch maps the bucket's +x to ``(cos, 0, -sin)``: the lip tilts down.
    """
    h, p, r = np.broadcast_arrays(
        np.asarray(heading_rad, float), np.asarray(pitch_rad, float), np.asarray(roll_rad, float)
    )
    ch, sh, cp, sp, cr, sr = np.cos(h), np.sin(h), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    rot = np.empty((*h.shape, 3, 3))
    rot[..., 0, 0] = ch * cp
    rot[..., 0, 1] = ch * sp * sr - sh * cr
    rot[..., 0, 2] = ch * sp * cr + sh * sr
    rot[..., 1, 0] = sh * cp
    rot[..., 1, 1] = sh * sp * sr + ch * cr
    rot[..., 1, 2] = sh * sp * cr - ch * sr
    rot[..., 2, 0] = -sp
    rot[..., 2, 1] = cp * sr
    rot[..., 2, 2] = cp * cr
    return rot


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` ordered ``(x, y, z, w)``."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty((*q.shape[:-1], 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_rpy(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch, yaw of rotation matrices ``(..., 3, 3)``.

    The inverse of :func:`rotation_matrices` with heading = yaw.
    """
    r = np.asarray(r)
    pitch = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return roll, pitch, yaw

