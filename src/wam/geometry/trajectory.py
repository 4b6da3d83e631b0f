"""Bucket trajectories: time-stamped lip positions, heading/pitch/roll and a phase per frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wam.errors import InputError
from wam.geometry.bucket import BucketPose

if TYPE_CHECKING:
    from wam.geometry.roi import RoiFrame

__all__ = ["PHASE_APPROACH", "PHASE_CURL", "PHASE_CUT", "PHASE_LIFT", "PHASE_NAMES", "BucketTrajectory"]

PHASE_APPROACH, PHASE_CUT, PHASE_CURL, PHASE_LIFT = 0, 1, 2, 3
PHASE_NAMES = ("approach", "cut", "curl", "lift")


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

    def _select(self, idx: np.ndarray, w: np.ndarray) -> BucketTrajectory:
        """Frames interpolated between ``idx`` and ``idx + 1`` with weights ``w`` in [0, 1]."""
        nxt = np.minimum(idx + 1, len(self) - 1)

        def lerp(v):
            ww = w.reshape(-1, *([1] * (v.ndim - 1)))
            return v[idx] * (1.0 - ww) + v[nxt] * ww

        heading = np.unwrap(self.heading_rad)
        return BucketTrajectory(
            lerp(self.t_s), lerp(self.lip_xyz), lerp(heading), lerp(self.pitch_rad), lerp(self.roll_rad),
            self.phase[idx].copy(), self.source,
        )

    def resampled(self, *, spacing_m: float = 0.1) -> BucketTrajectory:
        """Linear interpolation so that consecutive lip positions are at most ``spacing_m`` apart [m].

        Every original frame is kept; each segment longer than the spacing is split into equal parts.
        Headings are unwrapped before interpolation; the phase of an inserted frame is that of the
        segment's first frame.
        """
        if spacing_m <= 0:
            raise ValueError(f"spacing_m must be positive, got {spacing_m}")
        n = len(self)
        if n < 2:
            return self._select(np.zeros(n, dtype=np.int64), np.zeros(n))
        seg = np.linalg.norm(np.diff(self.lip_xyz, axis=0), axis=1)
        # The 1e-9 guards against a segment of exactly k spacings being split into k + 1 parts.
        parts = np.maximum(1, np.ceil(seg / spacing_m - 1e-9)).astype(np.int64)
        idx = np.repeat(np.arange(n - 1), parts)
        starts = np.cumsum(parts) - parts
        w = (np.arange(idx.size) - np.repeat(starts, parts)) / np.repeat(parts, parts)
        idx = np.append(idx, n - 2)
        w = np.append(w, 1.0)
        return self._select(idx, w)

    def transformed(self, frame: RoiFrame) -> BucketTrajectory:
        """This trajectory in an ROI frame (x, y shifted and rotated; z, pitch and roll unchanged)."""
        lip = self.lip_xyz.copy()
        lip[:, :2] = frame.to_local(self.lip_xyz[:, :2])
        return BucketTrajectory(self.t_s.copy(), lip, self.heading_rad - frame.heading_rad,
                                self.pitch_rad.copy(), self.roll_rad.copy(), self.phase.copy(), self.source)

    def path_length_m(self) -> float:
        """Length of the lip's path [m]."""
        return float(np.linalg.norm(np.diff(self.lip_xyz, axis=0), axis=1).sum())
