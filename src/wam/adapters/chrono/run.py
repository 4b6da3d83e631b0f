"""One Chrono output folder (a run): its particle frames in order, checked, and the bucket pose per frame.

The particle files are found with the profile's glob; the frame number is the last run of digits in
a name, and frame ``n`` is at ``n * frame_dt_s``. Every file's header must equal the first one's, the
numbers must be consecutive (a missing frame is an error naming it), and the tool must have a pose
at every frame: from a mesh per frame (rigidly fitted to the reference mesh) or from the pose log.
Particles are read only for the frames a conversion needs.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wam.errors import InputError
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket, BucketPose
from wam.geometry.rotation import matrix_to_rpy, quaternion_to_matrix

from .formats import (
    check_header,
    detect_format,
    read_header,
    read_particle_frame,
    read_pose_log,
    read_vtk_mesh,
)
from .profile import ChronoProfile

__all__ = ["ChronoRun", "open_run"]

_SUFFIXES = (".csv", ".h5", ".hdf5")
_DIGITS = re.compile(r"(\d+)(?!.*\d)")


def _numbered(folder: Path, paths: list[Path], what: str) -> tuple[list[Path], np.ndarray]:
    """``paths`` ordered by frame number; a repeated or missing number is an error naming the file."""
    files = []
    for p in paths:
        m = _DIGITS.search(p.stem)
        if m is None:
            raise InputError(f"{p}: {what} file name holds no frame number")
        files.append((int(m.group(1)), p))
    files.sort()
    nums = np.array([n for n, _ in files], dtype=np.int64)
    dup = np.flatnonzero(np.diff(nums) == 0)
    if dup.size:
        a, b = files[dup[0]][1], files[dup[0] + 1][1]
        raise InputError(f"{folder}: {a.name} and {b.name} are both {what} frame {nums[dup[0]]} "
                         f"(mixed formats?)")
    gap = np.flatnonzero(np.diff(nums) != 1)
    if gap.size:
        k = int(gap[0])
        raise InputError(f"{files[k + 1][1]}: frame gap: {what} frames {nums[k] + 1}..{nums[k + 1] - 1} are "
                         f"missing after {files[k][1].name}")
    return [p for _, p in files], nums


def _matching(folder: Path, pattern: str) -> list[Path]:
    return [p for p in sorted(folder.iterdir()) if p.is_file() and fnmatch.fnmatch(p.name, pattern)]


def _kabsch(ref: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Rotation R, translation t with ``pts ~ ref @ R.T + t`` and the fit's RMS residual [m]."""
    cr, cp = ref.mean(axis=0), pts.mean(axis=0)
    h = (ref - cr).T @ (pts - cp)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = cp - rot @ cr
    rms = float(np.sqrt(np.mean(np.sum((ref @ rot.T + t - pts) ** 2, axis=1))))
    return rot, t, rms


@dataclass
class ChronoRun:
    """A checked run: frame files, times, the bucket pose per frame (world, m), particle access."""

    folder: Path
    profile: ChronoProfile
    files: list[Path]
    numbers: np.ndarray
    format: str
    header: tuple[str, ...]
    bucket_pose: BucketPose  # batch (F,)

    @property
    def t_s(self) -> np.ndarray:
        return self.numbers * self.profile.frame_dt_s

    def __len__(self) -> int:
        return len(self.files)

    def particles(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Sphere centres ``(P, 3)`` (world, m) and radii ``(P,)`` [m] of frame index ``k``."""
        prof = self.profile
        frame = read_particle_frame(self.files[k], self.format, self.header, radius=prof.radius,
                                    clump_templates=prof.clump_templates)
        return prof.to_world(frame.centres), frame.radii * prof.length_scale


def _tool_from_meshes(folder: Path, prof: ChronoProfile, numbers: np.ndarray, bucket: Bucket):
    files, nums = _numbered(folder, _matching(folder, prof.mesh_pattern), "tool mesh")
    if not files:
        raise InputError(f"{folder}: no tool mesh matches {prof.mesh_pattern!r} (profile tool.mesh_pattern)")
    have = dict(zip(nums.tolist(), files, strict=True))
    missing = [n for n in numbers.tolist() if n not in have]
    if missing:
        raise InputError(f"{folder}: frame gap: no tool mesh for particle frame {missing[0]} "
                         f"({prof.mesh_pattern!r})")
    if prof.reference_mesh is None:
        ref, scale_ref = np.asarray(bucket.mesh().vertices, float), None
    else:
        path = Path(prof.reference_mesh)
        path = path if path.is_absolute() else folder / path
        ref, _ = read_vtk_mesh(path)
        scale_ref = path
    if scale_ref is not None:
        ref = prof.to_world(ref)  # the reference's own axes and units, as the frames'
    rots, trans = [], []
    for n in numbers.tolist():
        pts, _ = read_vtk_mesh(have[n])
        pts = prof.to_world(pts)
        if len(pts) != len(ref):
            raise InputError(f"{have[n]}: the tool mesh has {len(pts)} points, its reference "
                             f"{prof.reference_mesh or 'wam bucket mesh'} has {len(ref)}")
        rot, t, rms = _kabsch(ref, pts)
        if rms > 0.01:
            raise InputError(f"{have[n]}: the tool mesh is not a rigid copy of its reference "
                             f"(RMS misfit {rms:.3f} m; set tool.reference_mesh)")
        rots.append(rot)
        trans.append(t)
    return np.array(rots), np.array(trans)


def _tool_from_log(folder: Path, prof: ChronoProfile, numbers: np.ndarray):
    path = folder / prof.pose_log
    if not path.exists():
        raise InputError(f"{path}: the tool pose log does not exist (profile tool.pose_log)")
    rows = read_pose_log(path)
    idx = np.round(rows[:, 0] / prof.frame_dt_s).astype(np.int64)
    if np.any(np.abs(rows[:, 0] - idx * prof.frame_dt_s) > 0.25 * prof.frame_dt_s):
        k = int(np.flatnonzero(np.abs(rows[:, 0] - idx * prof.frame_dt_s) > 0.25 * prof.frame_dt_s)[0])
        raise InputError(f"{path}: row {k + 1} at t = {rows[k, 0]:.6g} s is off the frame clock "
                         f"(frame_dt_s {prof.frame_dt_s})")
    where = {n: k for k, n in enumerate(idx.tolist())}
    missing = [n for n in numbers.tolist() if n not in where]
    if missing:
        raise InputError(f"{path}: frame gap: no tool pose at frame {missing[0]} "
                         f"(t = {missing[0] * prof.frame_dt_s:.6g} s)")
    sel = rows[[where[n] for n in numbers.tolist()]]
    # ChWriterCSV writes e0..e3 = (w, x, y, z); the geometry core takes (x, y, z, w).
    rot = prof.rotation_to_world(quaternion_to_matrix(np.roll(sel[:, 4:], -1, axis=-1)))
    return rot, prof.to_world(sel[:, 1:4])


def open_run(folder: str | Path, profile: ChronoProfile, *, bucket: Bucket = DEFAULT_BUCKET) -> ChronoRun:
    """Find, order and check a run's frames and derive the bucket pose at each (see module doc)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder of Chrono output frames")
    # The particle glob (step*) may match the tool's files too: those are set aside.
    excluded = {p.name for p in _matching(folder, profile.mesh_pattern)} | {profile.pose_log}
    files, numbers = _numbered(folder, [p for p in _matching(folder, profile.pattern)
                                        if p.name not in excluded and p.suffix.lower() in _SUFFIXES],
                               "particle")
    if not files:
        raise InputError(f"{folder}: no particle frame matches {profile.pattern!r} "
                         f"(profile particles.pattern)")
    header = read_header(files[0])
    fmt = detect_format(files[0], header) if profile.format == "auto" else profile.format
    check_header(files[0], header, fmt)
    for p in files[1:]:
        if p.suffix.lower() != files[0].suffix.lower():
            raise InputError(f"{p}: mixed formats in one run ({files[0].name} is {files[0].suffix} output)")
        h = read_header(p)
        if h != header:
            raise InputError(f"{p}: mixed headers: {','.join(h)!r} where {files[0].name} has "
                             f"{','.join(header)!r}")
    if profile.tool_source == "mesh":
        rot, lip_tool = _tool_from_meshes(folder, profile, numbers, bucket)
    else:
        rot, lip_tool = _tool_from_log(folder, profile, numbers)
    tb = profile.tool_to_bucket
    r_b = rot @ tb[:3, :3]
    lip = lip_tool + rot @ tb[:3, 3]
    roll, pitch, heading = matrix_to_rpy(r_b)
    pose = BucketPose(lip, np.unwrap(heading), pitch, roll)
    return ChronoRun(folder, profile, files, numbers, fmt, header, pose)
