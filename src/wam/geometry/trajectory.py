"""Bucket trajectories: time-stamped lip positions, heading/pitch/roll and a phase per frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from wam.errors import InputError
from wam.geometry.bucket import BucketPose

if TYPE_CHECKING:
    from wam.geometry.roi import RoiFrame

__all__ = ["PHASE_APPROACH", "PHASE_CURL", "PHASE_CUT", "PHASE_LIFT", "PHASE_NAMES", "BucketTrajectory"]

PHASE_APPROACH, PHASE_CUT, PHASE_CURL, PHASE_LIFT = 0, 1, 2, 3
PHASE_NAMES = ("approach", "cut", "curl", "lift")


@njit(cache=True)
def _resample_table(t, lip, heading, pitch, roll, spacing):
    """Resampled ``(M, 7)`` table ``[t, x, y, z, heading, pitch, roll]`` and each frame's source segment.

    One numba pass (the planner resamples many candidate paths per decision). Headings are unwrapped
    so that interpolation never turns the long way round.
    """
    n = lip.shape[0]
    parts = np.empty(n - 1, dtype=np.int64)
    total = 1
    for k in range(n - 1):
        dx = lip[k + 1, 0] - lip[k, 0]
        dy = lip[k + 1, 1] - lip[k, 1]
        dz = lip[k + 1, 2] - lip[k, 2]
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        # The 1e-9 keeps a segment of exactly m spacings from being split into m + 1 parts.
        parts[k] = max(1, int(np.ceil(d / spacing - 1e-9)))
        total += parts[k]
    src = np.empty((n, 7))
    turns = 0.0
    for k in range(n):
        if k > 0:
            jump = heading[k] - heading[k - 1]
            turns -= np.round(jump / (2.0 * np.pi))
        src[k, 0] = t[k]
        src[k, 1] = lip[k, 0]
        src[k, 2] = lip[k, 1]
        src[k, 3] = lip[k, 2]
        src[k, 4] = heading[k] + 2.0 * np.pi * turns
        src[k, 5] = pitch[k]
        src[k, 6] = roll[k]
    out = np.empty((total, 7))
    seg = np.empty(total, dtype=np.int64)
    m = 0
    for k in range(n - 1):
        for q in range(parts[k]):
            w = q / parts[k]
            for c in range(7):
                out[m, c] = src[k, c] * (1.0 - w) + src[k + 1, c] * w
            seg[m] = k
            m += 1
    for c in range(7):
        out[m, c] = src[n - 1, c]
    seg[m] = n - 1
    return out, seg


@dataclass
class BucketTrajectory:
    """The bucket's path through one scoop, F frames.

    Attributes:
        t_s: Time of each frame [s], shape ``(F,)``, non-decreasing.
        lip_xyz: Lip position [m], shape ``(F, 3)``, in the world (or an ROI frame after
            :meth:`transformed`).
        heading_rad: Heading about z [rad], shape ``(F,)``.
        pitch_rad: Pitch about the bucket's y axis, positive lip down [rad], shape ``(F,)``.
        roll_rad: Roll about the bucket's x axis [rad], shape ``(F,)``.
        phase: Phase per frame, ``uint8`` (0 approach, 1 cut, 2 curl, 3 lift), shape ``(F,)``.
        source: Where the trajectory came from, used in error messages.
    """

    t_s: np.ndarray
    lip_xyz: np.ndarray
    heading_rad: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray
    phase: np.ndarray
    source: str = "trajectory"

    def __post_init__(self):
        self.t_s = np.asarray(self.t_s, dtype=np.float64)
        self.lip_xyz = np.asarray(self.lip_xyz, dtype=np.float64)
        n = self.t_s.shape[0] if self.t_s.ndim == 1 else -1
        for name in ("heading_rad", "pitch_rad", "roll_rad"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.ndim == 0 and n >= 0:
                v = np.full(n, float(v))
            setattr(self, name, v)
        self.phase = np.asarray(self.phase).astype(np.uint8, copy=False)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def validate(self) -> BucketTrajectory:
        """Check shapes, finiteness and monotone time; raise one :class:`InputError` naming the problem."""
        n = self.t_s.shape[0] if self.t_s.ndim == 1 else None
        if n is None or n < 1:
            raise InputError(f"{self.source}: t_s must be a non-empty 1-D array, got shape {self.t_s.shape}")
        expected = {"lip_xyz": (n, 3), "heading_rad": (n,), "pitch_rad": (n,), "roll_rad": (n,),
                    "phase": (n,)}
        for name, shape in expected.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise InputError(f"{self.source}: {name} must have shape {shape} for {n} frames, got {got}")
        for name in ("t_s", "lip_xyz", "heading_rad", "pitch_rad", "roll_rad"):
            v = getattr(self, name)
            if not np.all(np.isfinite(v)):
                bad = np.flatnonzero(~np.isfinite(v).reshape(n, -1).all(axis=1))
                raise InputError(f"{self.source}: {name} is not finite at frames {bad[:5].tolist()}")
        dt = np.diff(self.t_s)
        if np.any(dt < 0):
            k = int(np.flatnonzero(dt < 0)[0])
            raise InputError(
                f"{self.source}: time goes backwards at frame {k + 1} "
                f"({self.t_s[k]:.6g} s -> {self.t_s[k + 1]:.6g} s)"
            )
        if np.any(self.phase > PHASE_LIFT):
            raise InputError(f"{self.source}: phase must be in 0..3 (approach, cut, curl, lift)")
        return self

    def poses(self) -> BucketPose:
        """All frames as one batched :class:`BucketPose` (batch shape ``(F,)``)."""
        return BucketPose(self.lip_xyz, self.heading_rad, self.pitch_rad, self.roll_rad)

    def resampled(self, *, spacing_m: float = 0.1) -> BucketTrajectory:
        """Linear interpolation so that consecutive lip positions are at most ``spacing_m`` apart [m].

        Every original frame is kept; each segment longer than the spacing is split into equal parts.
        Headings are unwrapped before interpolation; the phase of an inserted frame is that of the
        segment's first frame.
        """
        if spacing_m <= 0:
            raise ValueError(f"spacing_m must be positive, got {spacing_m}")
        if len(self) < 2:
            return self.copy()
        table, seg = _resample_table(self.t_s, np.ascontiguousarray(self.lip_xyz), self.heading_rad,
                                     self.pitch_rad, self.roll_rad, float(spacing_m))
        return BucketTrajectory(table[:, 0], table[:, 1:4], table[:, 4], table[:, 5], table[:, 6],
                                self.phase[seg], self.source)

    def copy(self) -> BucketTrajectory:
        """A deep copy."""
        return BucketTrajectory(self.t_s.copy(), self.lip_xyz.copy(), self.heading_rad.copy(),
                                self.pitch_rad.copy(), self.roll_rad.copy(), self.phase.copy(), self.source)

    def transformed(self, frame: RoiFrame) -> BucketTrajectory:
        """This trajectory in an ROI frame (x, y shifted and rotated; z, pitch and roll unchanged)."""
        lip = self.lip_xyz.copy()
        lip[:, :2] = frame.to_local(self.lip_xyz[:, :2])
        return BucketTrajectory(self.t_s.copy(), lip, self.heading_rad - frame.heading_rad,
                                self.pitch_rad.copy(), self.roll_rad.copy(), self.phase.copy(), self.source)

    def path_length_m(self) -> float:
        """Length of the lip's path [m]."""
        return float(np.linalg.norm(np.diff(self.lip_xyz, axis=0), axis=1).sum())
