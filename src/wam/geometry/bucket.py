"""A parametric wheel-loader bucket: profile, rated capacity, keypoints, footprint, mesh, interior test.

Bucket frame (ARCHITECTURE.md): origin at the midpoint of the cutting edge (the lip), x forward,
y left, z up. The floor runs back from the lip along -x; the lower face of the floor plate lies in
z = 0, so at zero pitch the lip and the floor rest flat on the ground.

Profile (the x-z section, identical across the width)::

          top (spill-guard) plate
      +---------------+ (x_top, back_height)
      |                 \\
      | back plate        \\  strike plane
      |                     \\
      (heel, radius r)        \\
       \\______floor_________ lip (0, 0)

The plates have thickness ``plate_thickness_m``; all named dimensions are *inner* dimensions
(what the load sees), plates grow outward, except the floor plate whose lower face is z = 0 and
whose upper face is z = t. The cutting edge is the plate's square front face; its lower corners
are the keypoints, its upper corner (0, t) starts the strike line. Both sections (cavity, and
plates + cavity) are convex, which the interior test and the footprint rely on.

Rated capacity follows ISO 7546 / SAE J742 for loader buckets: the struck capacity is the volume
enclosed by the plates and the strike plane (the plane through the cutting edge and the front edge
of the top plate); the heaped capacity adds a heap with 2:1 slopes (rise:run 1:2, about 26.6 deg)
on every side of the strike rectangle (length L = strike-line length, width W = inner width), a hip
roof of volume ``W L^2 / 8 - L^3 / 24`` (for W >= L). The side plates here have no cut-back, so
the struck capacity is the cavity cross-section area times the inner width.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from wam.geometry.rotation import rotation_matrices

__all__ = ["DEFAULT_BUCKET", "Bucket", "BucketPose", "convex_hull_2d", "heap_volume_m3", "rotation_matrices"]

# Segments used to sample the heel arc. The capacity is computed from the same polygon the interior
# test uses, so the two agree exactly; 12 segments keep the polygon within 0.1% of the true arc area.
_ARC_SEGMENTS = 12
# Coarser arc for the footprint: the outer heel arc barely shows in plan view.
_FOOTPRINT_ARC_SEGMENTS = 4


def heap_volume_m3(*, strike_length_m: float, width_m: float) -> float:
    """Volume of the ISO 7546 / SAE J742 2:1 heap on a ``W x L`` strike rectangle [m^3].

    The heap surface is half the distance to the rectangle's boundary (a hip roof):
    ``W L^2 / 8 - L^3 / 24`` for ``W >= L`` (the roles swap otherwise).
    """
    w, length = max(width_m, strike_length_m), min(width_m, strike_length_m)
    return w * length**2 / 8.0 - length**3 / 24.0


@dataclass(frozen=True)
class BucketPose:
    """Pose(s) of the bucket frame in the world; every field may carry a leading batch shape ``(F,)``.

    Attributes:
        lip_xyz: Lip (cutting-edge midpoint) position in the world [m], shape ``(..., 3)``.
        heading_rad: Rotation about world z [rad]; 0 faces +x.
        pitch_rad: Rotation about the bucket's y axis [rad]; positive tilts the lip down.
        roll_rad: Rotation about the bucket's x axis [rad]; positive lifts the left (+y) side.
    """

    lip_xyz: np.ndarray
    heading_rad: np.ndarray | float = 0.0
    pitch_rad: np.ndarray | float = 0.0
    roll_rad: np.ndarray | float = 0.0

    def __post_init__(self):
        lip = np.asarray(self.lip_xyz, dtype=float)
        if lip.shape[-1:] != (3,):
            raise ValueError(f"lip_xyz must end in 3 components, got shape {lip.shape}")
        object.__setattr__(self, "lip_xyz", lip)
        for name in ("heading_rad", "pitch_rad", "roll_rad"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return np.broadcast_shapes(
            self.lip_xyz.shape[:-1], self.heading_rad.shape, self.pitch_rad.shape, self.roll_rad.shape
        )

    def rotation(self) -> np.ndarray:
        """Bucket-to-world rotation matrices, shape ``batch_shape + (3, 3)``."""
        rot = rotation_matrices(self.heading_rad, self.pitch_rad, self.roll_rad)
        return np.broadcast_to(rot, (*self.batch_shape, 3, 3))

    def to_world(self, points_bucket: np.ndarray) -> np.ndarray:
        """Bucket-frame points ``(P, 3)`` to world, shape ``batch_shape + (P, 3)``."""
        shape = self.batch_shape
        pts = np.ascontiguousarray(points_bucket, dtype=np.float64).reshape(-1, 3)

        def flat(v, tail=()):
            if v.shape == (*shape, *tail) and v.flags.c_contiguous:
                return v.reshape(-1, *tail)
            return np.ascontiguousarray(np.broadcast_to(v, (*shape, *tail)).reshape(-1, *tail))

        lip = flat(self.lip_xyz, (3,))
        out = np.empty((lip.shape[0], pts.shape[0], 3))
        _pose_points(lip, flat(self.heading_rad), flat(self.pitch_rad), flat(self.roll_rad), pts, out)
        return out.reshape(*shape, pts.shape[0], 3)

    def to_bucket(self, points_world: np.ndarray) -> np.ndarray:
        """World points ``(P, 3)`` into the frame of a single pose, shape ``(P, 3)``."""
        if self.batch_shape != ():
            raise ValueError("to_bucket needs a single pose")
        return (np.asarray(points_world, float) - self.lip_xyz) @ self.rotation()

    def __getitem__(self, index) -> BucketPose:
        shape = self.batch_shape
        return BucketPose(
            np.broadcast_to(self.lip_xyz, (*shape, 3))[index],
            np.broadcast_to(self.heading_rad, shape)[index],
            np.broadcast_to(self.pitch_rad, shape)[index],
            np.broadcast_to(self.roll_rad, shape)[index],
        )


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Convex hull (Andrew's monotone chain) of ``(P, 2)`` points, counter-clockwise, no repeats."""
    pts = np.unique(np.asarray(points, float), axis=0)  # sorted by x then y
    if len(pts) < 3:
        return pts

    def half(seq):
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) > 1e-12:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


@njit(cache=True)
def _pose_points(lip, heading, pitch, roll, pts, out):
    """``out[f, p] = lip[f] + Rz(heading) Ry(pitch) Rx(roll) pts[p]`` for every frame (numba kernel)."""
    for f in range(lip.shape[0]):
        ch, sh = np.cos(heading[f]), np.sin(heading[f])
        cp, sp = np.cos(pitch[f]), np.sin(pitch[f])
        cr, sr = np.cos(roll[f]), np.sin(roll[f])
        r00, r01, r02 = ch * cp, ch * sp * sr - sh * cr, ch * sp * cr + sh * sr
        r10, r11, r12 = sh * cp, sh * sp * sr + ch * cr, sh * sp * cr - ch * sr
        r20, r21, r22 = -sp, cp * sr, cp * cr
        for p in range(pts.shape[0]):
            x, y, z = pts[p, 0], pts[p, 1], pts[p, 2]
            out[f, p, 0] = lip[f, 0] + r00 * x + r01 * y + r02 * z
            out[f, p, 1] = lip[f, 1] + r10 * x + r11 * y + r12 * z
            out[f, p, 2] = lip[f, 2] + r20 * x + r21 * y + r22 * z


@njit(cache=True)
def _footprints_from_vertices(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame convex hull (monotone chain) of ``(F, P, >=2)`` points, CCW, padded with the last vertex.

    Returns the padded contours ``(F, P, 2)`` and the number of distinct corners of each.
    """
    n_frames, n_pts = points.shape[0], points.shape[1]
    out = np.empty((n_frames, n_pts, 2))
    counts = np.empty(n_frames, dtype=np.int64)
    work = np.empty((2 * n_pts + 1, 2))
    sx = np.empty(n_pts)
    sy = np.empty(n_pts)
    for f in range(n_frames):
        # Insertion sort by (x, y): P is small (about 20), cheaper than argsort's allocation.
        for m in range(n_pts):
            x, y = points[f, m, 0], points[f, m, 1]
            k = m
            while k > 0 and (sx[k - 1] > x or (sx[k - 1] == x and sy[k - 1] > y)):
                sx[k], sy[k] = sx[k - 1], sy[k - 1]
                k -= 1
            sx[k], sy[k] = x, y
        k = 0
        for step in range(2):  # lower hull, then upper hull
            start = k
            for m in range(n_pts):
                q = m if step == 0 else n_pts - 1 - m
                qx, qy = sx[q], sy[q]
                while k >= start + 2:
                    ax, ay = work[k - 2, 0], work[k - 2, 1]
                    bx, by = work[k - 1, 0], work[k - 1, 1]
                    if (bx - ax) * (qy - ay) - (by - ay) * (qx - ax) > 1e-12:
                        break
                    k -= 1
                work[k, 0], work[k, 1] = qx, qy
                k += 1
            k -= 1  # the last point of each half starts the other
        k = max(k, 1)
        counts[f] = k
        for m in range(n_pts):
            src = m if m < k else k - 1
            out[f, m, 0], out[f, m, 1] = work[src, 0], work[src, 1]
    return out, counts


def _arc(center, radius, a0, a1, n):
    t = np.linspace(a0, a1, n + 1)
    return np.stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)], axis=1)


@dataclass(frozen=True)
class Bucket:
    """A parametric wheel-loader bucket (all lengths in metres, inner dimensions).

    The defaults give a heaped (rated) capacity of 6.0 m^3 (paper: C = 6 m^3) with a 3.2 m inner
    width (3.26 m over the side plates, inside the +-1.65 m corridor).

    Attributes:
        width_m: Inner width between the side plates [m].
        floor_length_m: Inner floor length from the lip back to the back plate [m].
        back_height_m: Height of the top plate's inner face above the lip plane [m].
        top_length_m: Length of the top (spill-guard) plate, forward from the back plate [m].
        corner_radius_m: Inner radius of the heel between floor and back plate [m].
        plate_thickness_m: Plate thickness [m].
    """

    width_m: float = 3.2
    floor_length_m: float = 1.7311
    back_height_m: float = 1.4
    top_length_m: float = 0.55
    corner_radius_m: float = 0.3
    plate_thickness_m: float = 0.03

    def __post_init__(self):
        t, r = self.plate_thickness_m, self.corner_radius_m
        checks = {
            "width_m": self.width_m > 0,
            "floor_length_m": self.floor_length_m > r,
            "back_height_m": self.back_height_m > t + r,
            "top_length_m": 0 <= self.top_length_m < self.floor_length_m,
            "corner_radius_m": r >= 0,
            "plate_thickness_m": t > 0,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"inconsistent bucket dimensions: {', '.join(bad)} ({self})")

    # ---- profile -------------------------------------------------------------------------------
    @property
    def outer_width_m(self) -> float:
        """Width over the side plates, the length of the cutting edge [m]."""
        return self.width_m + 2.0 * self.plate_thickness_m

    @property
    def top_front_xz(self) -> np.ndarray:
        """Inner front edge of the top plate (upper end of the strike line), bucket frame [m]."""
        return np.array([-self.floor_length_m + self.top_length_m, self.back_height_m])

    @property
    def strike_length_m(self) -> float:
        """Length of the strike line from the cutting edge to the top plate's front edge [m]."""
        return float(np.hypot(*(self.top_front_xz - self.strike_origin_xz)))

    @property
    def strike_origin_xz(self) -> np.ndarray:
        """Lower end of the strike line: the inner (upper) corner of the cutting edge [m]."""
        return np.array([0.0, self.plate_thickness_m])

    def _inner_chain(self, arc_segments: int) -> np.ndarray:
        t, r, lf = self.plate_thickness_m, self.corner_radius_m, self.floor_length_m
        heel = _arc((-lf + r, t + r), r, -np.pi / 2, -np.pi, arc_segments) if r > 0 else np.array([[-lf, t]])
        return np.vstack([[self.strike_origin_xz], heel, [[-lf, self.back_height_m]], [self.top_front_xz]])

    def _outer_chain(self, arc_segments: int) -> np.ndarray:
        t, r, lf, hb = self.plate_thickness_m, self.corner_radius_m, self.floor_length_m, self.back_height_m
        heel = _arc((-lf + r, t + r), r + t, -np.pi / 2, -np.pi, arc_segments)
        x_top = self.top_front_xz[0]
        # The top plate's front face lies in the strike plane, which keeps the section convex.
        x_top_outer = x_top * (hb + t - t) / (hb - t)
        return np.vstack([[self.strike_origin_xz, [0.0, 0.0]], heel,
                          [[-lf - t, hb + t], [x_top_outer, hb + t], [x_top, hb]]])

    @cached_property
    def cavity_profile_xz(self) -> np.ndarray:
        """Cavity section (struck region): convex polygon in x-z, cutting edge first, clockwise [m]."""
        return self._inner_chain(_ARC_SEGMENTS)

    @cached_property
    def outer_profile_xz(self) -> np.ndarray:
        """Outer section (plates and cavity, closed by the strike line), convex polygon in x-z [m]."""
        return self._outer_chain(_ARC_SEGMENTS)

    @staticmethod
    def _polygon_area(poly: np.ndarray) -> float:
        x, z = poly[:, 0], poly[:, 1]
        return 0.5 * abs(float(np.dot(x, np.roll(z, -1)) - np.dot(z, np.roll(x, -1))))

    @property
    def struck_capacity_m3(self) -> float:
        """Struck capacity (ISO 7546 / SAE J742): cavity section area below the strike plane x width."""
        return self._polygon_area(self.cavity_profile_xz) * self.width_m

    @property
    def heap_capacity_m3(self) -> float:
        """Volume of the 2:1 heap above the strike plane [m^3]."""
        return heap_volume_m3(strike_length_m=self.strike_length_m, width_m=self.width_m)

    @property
    def heaped_capacity_m3(self) -> float:
        """Heaped (rated) capacity: struck capacity plus the 2:1 heap [m^3]."""
        return self.struck_capacity_m3 + self.heap_capacity_m3

    def interior_volume_m3(self, *, include_heap: bool = True) -> float:
        """Volume of the region :meth:`contains` accepts: heaped or struck capacity [m^3]."""
        return self.heaped_capacity_m3 if include_heap else self.struck_capacity_m3

    # ---- keypoints and footprint ---------------------------------------------------------------
    @cached_property
    def edge_keypoints_bucket(self) -> np.ndarray:
        """The two lower cutting-edge corners in the bucket frame, ``[right (-y), left (+y)]`` [m]."""
        h = 0.5 * self.outer_width_m
        return np.array([[0.0, -h, 0.0], [0.0, h, 0.0]])

    @cached_property
    def hull_vertices_bucket(self) -> np.ndarray:
        """Vertices of the convex outer body (outer profile across the outer width), bucket frame."""
        prof = self._outer_chain(_FOOTPRINT_ARC_SEGMENTS)
        h = 0.5 * self.outer_width_m
        n = len(prof)
        verts = np.empty((2 * n, 3))
        verts[:n, 0], verts[:n, 1], verts[:n, 2] = prof[:, 0], -h, prof[:, 1]
        verts[n:, 0], verts[n:, 1], verts[n:, 2] = prof[:, 0], h, prof[:, 1]
        return verts

    def edge_keypoints(self, poses: BucketPose) -> np.ndarray:
        """World positions of the two lower cutting-edge corners, ``batch + (2, 3)``, right then left."""
        return poses.to_world(self.edge_keypoints_bucket)

    def footprint(self, poses: BucketPose) -> np.ndarray:
        """2-D convex contour of the bucket projected on the ground plane, ``batch + (K, 2)``, CCW.

        K is fixed (the number of body hull vertices); a contour with fewer corners repeats its last
        vertex, which leaves area and overlap tests unchanged.
        """
        return self.footprint_and_keypoints(poses)[0]

    def footprint_and_keypoints(self, poses: BucketPose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`footprint` and :meth:`edge_keypoints` in one pass, plus each contour's corner count.

        The contours are trimmed to the largest corner count over the batch (still padded by repeating
        the last vertex); the sweep rasteriser uses this to skip the padding.
        """
        verts = np.vstack([self.hull_vertices_bucket, self.edge_keypoints_bucket])
        world = poses.to_world(verts)
        shape = world.shape[:-2]
        n_hull = len(self.hull_vertices_bucket)
        flat = world.reshape(-1, world.shape[-2], 3)
        hull, counts = _footprints_from_vertices(flat[:, :n_hull])
        k = max(int(counts.max()), 1) if counts.size else n_hull
        return (hull[:, :k].reshape(*shape, k, 2), flat[:, n_hull:].reshape(*shape, 2, 3),
                counts.reshape(shape))

    # ---- interior ------------------------------------------------------------------------------
    def contains(self, points: np.ndarray, pose: BucketPose | None = None, *,
                 include_heap: bool = True) -> np.ndarray:
        """Mask of world points ``(P, 3)`` inside the cavity (and below the 2:1 heap if ``include_heap``).

        With ``pose=None`` the points are taken in the bucket frame.
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (P, 3), got {pts.shape}")
        local = pts if pose is None else pose.to_bucket(pts)
        x, y, z = local[:, 0], local[:, 1], local[:, 2]
        half_w = 0.5 * self.width_m
        in_width = np.abs(y) <= half_w
        # Cavity: a convex polygon traversed clockwise in (x, z): inside iff right of every edge.
        # One edge at a time keeps memory at O(P) for MPM-sized particle sets.
        poly = self.cavity_profile_xz
        inside = in_width.copy()
        for (ax, az), (bx, bz) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            inside &= (bx - ax) * (z - az) - (bz - az) * (x - ax) <= 0.0
        if not include_heap:
            return inside
        # Heap: strike-plane coordinates u (along the strike line from the lip) and h (outward normal).
        s0 = self.strike_origin_xz
        length = self.strike_length_m
        e_u = (self.top_front_xz - s0) / length
        e_n = np.array([e_u[1], -e_u[0]])  # forward-up, out of the cavity
        u = x * e_u[0] + (z - s0[1]) * e_u[1]
        h = x * e_n[0] + (z - s0[1]) * e_n[1]
        dist = np.minimum(np.minimum(u, length - u), np.minimum(y + half_w, half_w - y))
        heap = (h > 0.0) & (h <= 0.5 * dist)
        return inside | heap

    # ---- mesh ----------------------------------------------------------------------------------
    def mesh(self, pose: BucketPose | None = None):
        """Closed, watertight ``trimesh.Trimesh`` of the plates (floor, heel, back, top, sides).

        The solid is the outer prism (outer section across the outer width) minus the cavity prism
        (cavity section across the inner width), open at the strike plane. Built face by face so that
        every edge joins exactly two faces (a valid MPM / SDF collider). ``pose`` places it in the world.
        """
        import trimesh

        outer, inner = self.outer_profile_xz, self.cavity_profile_xz
        hw, how = 0.5 * self.width_m, 0.5 * self.outer_width_m
        ys = (-how, -hw, hw, how)
        verts: list[tuple[float, float, float]] = []
        index: dict[tuple[float, float, float], int] = {}

        def vid(x, y, z):
            key = (float(x), float(y), float(z))
            if key not in index:
                index[key] = len(verts)
                verts.append(key)
            return index[key]

        faces: list[tuple[int, int, int]] = []

        def quad(a, b, c, d):
            faces.append((a, b, c))
            faces.append((a, c, d))

        def fan(poly, y, flip):
            # Fan from the centroid: the outer section has a straight angle where the top plate's
            # front face meets the strike line, which a fan from a corner would turn into a sliver.
            ids = [vid(px, y, pz) for px, pz in poly]
            cx, cz = poly.mean(axis=0)
            c = vid(cx, y, cz)
            for k in range(len(ids)):
                a, b = ids[k], ids[(k + 1) % len(ids)]
                faces.append((c, b, a) if flip else (c, a, b))

        # Outer band: each outer-chain edge across the three width strips (split at +-hw so the
        # mouth rims and the inner band meet it edge to edge).
        for (x0, z0), (x1, z1) in itertools.pairwise(outer):
            for ya, yb in itertools.pairwise(ys):
                quad(vid(x0, ya, z0), vid(x1, ya, z1), vid(x1, yb, z1), vid(x0, yb, z0))
        # Inner band (cavity walls) across the inner width.
        for (x0, z0), (x1, z1) in itertools.pairwise(inner):
            quad(vid(x0, -hw, z0), vid(x0, hw, z0), vid(x1, hw, z1), vid(x1, -hw, z1))
        # Mouth rims: the side plates' front faces along the strike line.
        (lx, lz), (tx, tz) = inner[0], inner[-1]
        for ya, yb in ((-how, -hw), (hw, how)):
            quad(vid(lx, ya, lz), vid(lx, yb, lz), vid(tx, yb, tz), vid(tx, ya, tz))
        # Side faces: outer faces of the side plates and the inner faces towards the cavity.
        fan(outer, -how, False)
        fan(outer, how, True)
        fan(inner, -hw, True)
        fan(inner, hw, False)
        mesh = trimesh.Trimesh(np.array(verts), np.array(faces), process=False)
        trimesh.repair.fix_normals(mesh)
        if pose is not None:
            if pose.batch_shape != ():
                raise ValueError("mesh needs a single pose")
            tf = np.eye(4)
            tf[:3, :3] = pose.rotation()
            tf[:3, 3] = pose.lip_xyz
            mesh.apply_transform(tf)
        return mesh


DEFAULT_BUCKET = Bucket()
