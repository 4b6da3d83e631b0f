"""The deterministic scoop-path generator: normalized action + terrain -> bucket trajectory.

Shared by every simulated domain (MinSlope, Newton MPM). For an action ``a`` (paper Table I, mapped by
:func:`wam.geometry.action.to_physical`) and a face anchor (a world point on the work face):

1. **Approach line.** It passes through ``anchor + lateral_offset * left`` with direction
   ``u = (cos psi, sin psi)`` (``left`` is ``u`` turned by +90 degrees). The loader comes from outside
   the workspace: the line is marched from where it enters Omega towards ``u``.
2. **Points.** The cutting start ``b`` is the first point where the terrain rises above
   ``face_threshold_m`` (linearly refined between samples); the entry point ``e = b - d_app u``; the
   cutting end ``c = b + l u``. If the line finds no face, ``b`` is the line point abreast of the anchor
   and ``face_found`` is False (the scoop then cuts only what lies there).
3. **Edge profile.** From ``e`` to ``b`` the lip skims the ground (z = 0). From ``b`` to ``c`` it follows
   the pre-scoop surface at a depth that ramps in (first ``ramp_in_fraction`` of the cut) to
   ``d_max`` and out again (last ``ramp_out_fraction``): the depth is vertical, like the dig-depth map
   (``depth_normal_to_surface`` measures it normal to the surface instead), and the lip never goes
   below ground.
4. **Machine attitude.** The wheels run on the floor the bucket has just cut (the track is narrower
   than the bucket), so wheel heights are the cut floor where the lip has passed and the terrain
   elsewhere; machine pitch and roll follow from the four wheel heights. The bucket rolls and pitches
   with the machine (its edge tilts across) until the curl.
5. **Curl and lift.** At ``c`` the bucket curls by ``kappa`` about the boom hinge (the lip rises on an
   arc), then lifts by ``lift_height_m`` while the machine reverses ``lift_reverse_m``.

Frames are at most ``spacing_m`` (0.1 m) apart along the approach and the cut. Timing: the approach at
``approach_speed_m_s * v``, the cut at ``cut_speed_m_s * v`` (``v`` the speed scale), curl and lift at
fixed durations. All lengths are metres, angles radians.

The heavy part (ray march, profile, attitude, corridor) is one numba kernel over a batch of actions,
so a planner can evaluate 128 candidates per decision in about a millisecond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from wam.geometry.action import ACTION_DIM, to_physical
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.trajectory import PHASE_APPROACH, PHASE_CURL, PHASE_CUT, PHASE_LIFT, BucketTrajectory

__all__ = [
    "ScoopPath",
    "ScoopPathConfig",
    "ScoopProfiles",
    "corridor_height",
    "scoop_path",
    "scoop_profiles",
]


@dataclass(frozen=True)
class ScoopPathConfig:
    """Constants of the path generator and of the loader it drives (SI units).

    Attributes:
        face_threshold_m: Terrain height that marks the face along the approach line [m].
        spacing_m: Largest lip spacing between frames on the approach and the cut [m].
        approach_speed_m_s: Nominal approach speed (times the speed scale) [m/s].
        cut_speed_m_s: Nominal crowd speed through the pile (times the speed scale) [m/s].
        ramp_in_fraction: Part of the cutting length over which the depth ramps in [-].
        ramp_out_fraction: Part of the cutting length over which the depth ramps out [-].
        max_slope_rad: Slope above which the normal-depth correction is capped [rad].
        hinge_xz_m: Boom-bucket hinge relative to the lip in the bucket frame (x back <0, z up) [m].
        curl_frames: Frames of the curl phase.
        curl_time_s: Duration of the curl [s].
        lift_height_m: Lip rise during the lift [m].
        lift_reverse_m: Machine travel backwards during the lift [m].
        lift_frames: Frames of the lift phase.
        lift_time_s: Duration of the lift [s].
        front_axle_behind_lip_m: Plan distance from the lip to the front axle [m].
        wheelbase_m: Front to rear axle [m].
        track_m: Wheel track (left to right wheel centres) [m].
        corridor_near_m, corridor_far_m: Corridor sampled between these distances behind e [m].
        corridor_samples: Number of distances sampled (paper: 24).
        corridor_half_width_m: Lateral half-width of the corridor about the heading [m] (paper: 1.65).
        corridor_lateral_samples: Lateral samples across the corridor width.
        max_frames: Upper bound on approach + cut frames (array sizing).
        depth_normal_to_surface: Measure the cutting depth normal to the surface (vertical offset
            d / cos(slope)) instead of vertically, as the dig-depth map does.
    """

    face_threshold_m: float = 0.15
    spacing_m: float = 0.1
    approach_speed_m_s: float = 1.8
    cut_speed_m_s: float = 1.0
    ramp_in_fraction: float = 0.25
    ramp_out_fraction: float = 0.15
    max_slope_rad: float = math.radians(50.0)
    hinge_xz_m: tuple[float, float] = (-1.3, 0.6)
    curl_frames: int = 10
    curl_time_s: float = 1.5
    lift_height_m: float = 1.5
    lift_reverse_m: float = 1.0
    lift_frames: int = 12
    lift_time_s: float = 2.0
    front_axle_behind_lip_m: float = 2.9
    wheelbase_m: float = 3.7
    track_m: float = 2.4
    corridor_near_m: float = 6.0
    corridor_far_m: float = 11.0
    corridor_samples: int = 24
    corridor_half_width_m: float = 1.65
    corridor_lateral_samples: int = 9
    max_frames: int = 128
    depth_normal_to_surface: bool = False

    def kernel_args(self) -> np.ndarray:
        return np.array(
            [
                self.face_threshold_m,
                self.spacing_m,
                self.ramp_in_fraction,
                self.ramp_out_fraction,
                math.tan(self.max_slope_rad),
                self.front_axle_behind_lip_m,
                self.wheelbase_m,
                self.track_m,
                self.corridor_near_m,
                self.corridor_far_m,
                float(self.corridor_samples),
                self.corridor_half_width_m,
                float(self.corridor_lateral_samples),
            ]
        )


DEFAULT_CONFIG = ScoopPathConfig()


@nb.njit(cache=True, inline="always")
def _bilinear(z, x0, y0, res, x, y):  # pragma: no cover - numba
    nx, ny = z.shape
    fx = (x - x0) / res - 0.5
    fy = (y - y0) / res - 0.5
    fx = min(max(fx, 0.0), nx - 1.0)
    fy = min(max(fy, 0.0), ny - 1.0)
    i = min(int(fx), nx - 2)
    j = min(int(fy), ny - 2)
    tx = fx - i
    ty = fy - j
    return (1 - tx) * ((1 - ty) * z[i, j] + ty * z[i, j + 1]) + tx * (
        (1 - ty) * z[i + 1, j] + ty * z[i + 1, j + 1]
    )


@nb.njit(cache=True, inline="always")
def _inside(x0, y0, x1, y1, x, y):  # pragma: no cover - numba
    return x >= x0 and x <= x1 and y >= y0 and y <= y1


@nb.njit(cache=True)
def _profiles_kernel(
    z,
    x0,
    y0,
    res,
    anchors,
    phys,
    cfg,
    max_frames,
    pts,
    found,
    n_app,
    n_cut,
    s_out,
    edge_out,
    pitch_out,
    roll_out,
    hcor,
):  # pragma: no cover
    nx, ny = z.shape
    xlo, ylo = x0, y0
    xhi, yhi = x0 + nx * res, y0 + ny * res
    thr, spacing, r_in, r_out, tan_max = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4]
    normal_depth = cfg[13] > 0.5
    a_front, wb, track = cfg[5], cfg[6], cfg[7]
    c_near, c_far, c_n, c_hw, c_nl = cfg[8], cfg[9], int(cfg[10]), cfg[11], int(cfg[12])
    step = 0.5 * res
    n = phys.shape[0]
    for k in range(n):
        psi = phys[k, 0]
        ux, uy = math.cos(psi), math.sin(psi)
        lx, ly = -uy, ux
        ox = anchors[k, 0] + phys[k, 1] * lx
        oy = anchors[k, 1] + phys[k, 1] * ly
        # Entry of the line into Omega, coming from -u: the largest t >= 0 backwards still inside.
        t_back = 1e9
        if ux > 1e-12:
            t_back = min(t_back, (ox - xlo) / ux)
        elif ux < -1e-12:
            t_back = min(t_back, (ox - xhi) / ux)
        if uy > 1e-12:
            t_back = min(t_back, (oy - ylo) / uy)
        elif uy < -1e-12:
            t_back = min(t_back, (oy - yhi) / uy)
        t_back = max(t_back, 0.0)
        sx, sy = ox - t_back * ux, oy - t_back * uy
        bx, by = ox, oy
        hit = False
        prev_h = _bilinear(z, x0, y0, res, sx, sy)
        t = 0.0
        limit = t_back + math.hypot(xhi - xlo, yhi - ylo)
        while t < limit:
            t += step
            px, py = sx + t * ux, sy + t * uy
            if not _inside(xlo, ylo, xhi, yhi, px, py):
                break
            h = _bilinear(z, x0, y0, res, px, py)
            if h > thr:
                w = (thr - prev_h) / (h - prev_h) if h > prev_h else 1.0
                tb = t - step + w * step
                bx, by = sx + tb * ux, sy + tb * uy
                hit = True
                break
            prev_h = h
        found[k] = hit
        d_app, length, d_max = phys[k, 2], phys[k, 3], phys[k, 4]
        ex, ey = bx - d_app * ux, by - d_app * uy
        cx, cy = bx + length * ux, by + length * uy
        pts[k, 0, 0], pts[k, 0, 1] = ex, ey
        pts[k, 1, 0], pts[k, 1, 1] = bx, by
        pts[k, 2, 0], pts[k, 2, 1] = cx, cy
        na = max(1, math.ceil(d_app / spacing - 1e-9))
        nc = max(1, math.ceil(length / spacing - 1e-9))
        if na + nc + 1 > max_frames:
            nc = max_frames - 1 - na
        n_app[k] = na
        n_cut[k] = nc
        # Lip heights along the path: s < 0 approach (on the ground), 0 <= s <= length cut.
        for f in range(na + nc + 1):
            if f <= na:
                s = -d_app + f * (d_app / na)
            else:
                s = (f - na) * (length / nc)
            s_out[k, f] = s
            if s <= 0.0:
                edge_out[k, f] = 0.0
                continue
            px, py = bx + s * ux, by + s * uy
            h = _bilinear(z, x0, y0, res, px, py)
            # Surface slope along the path (central difference over one cell).
            hp = _bilinear(z, x0, y0, res, px + res * ux, py + res * uy)
            hm = _bilinear(z, x0, y0, res, px - res * ux, py - res * uy)
            slope = min(abs(hp - hm) / (2.0 * res), tan_max)
            frac = s / length
            ramp = min(1.0, frac / r_in, (1.0 - frac) / r_out)
            ramp = max(ramp, 0.0)
            depth = d_max * ramp * (math.sqrt(1.0 + slope * slope) if normal_depth else 1.0)
            edge_out[k, f] = max(h - depth, 0.0)
        # Machine attitude: wheels on the cut floor where the lip has passed, terrain elsewhere.
        nf = na + nc + 1
        for f in range(nf):
            s_lip = s_out[k, f]
            zsum_front = 0.0
            zsum_rear = 0.0
            zleft = 0.0
            zright = 0.0
            for axle in range(2):
                s_w = s_lip - a_front - axle * wb
                # Cut floor at s_w (linear in the profile), only if the lip has passed it.
                floor = 1e9
                if s_w >= s_out[k, 0] and s_w <= s_lip:
                    g = 0
                    while g < nf - 2 and s_out[k, g + 1] < s_w:
                        g += 1
                    ds = s_out[k, g + 1] - s_out[k, g]
                    w = (s_w - s_out[k, g]) / ds if ds > 0 else 0.0
                    w = min(max(w, 0.0), 1.0)
                    floor = (1 - w) * edge_out[k, g] + w * edge_out[k, g + 1]
                for side in range(2):
                    off = (0.5 if side == 0 else -0.5) * track
                    px = bx + s_w * ux + off * lx
                    py = by + s_w * uy + off * ly
                    hz = _bilinear(z, x0, y0, res, px, py)
                    hz = min(hz, floor)
                    if axle == 0:
                        zsum_front += hz
                    else:
                        zsum_rear += hz
                    if side == 0:
                        zleft += hz
                    else:
                        zright += hz
            # Positive pitch tilts the nose down: front lower than rear.
            pitch_out[k, f] = math.atan2(0.5 * (zsum_rear - zsum_front), wb)
            # Positive roll lifts the left side.
            roll_out[k, f] = math.atan2(0.5 * (zleft - zright), track)
        # Corridor: highest terrain 6-11 m behind e across +-1.65 m, samples inside Omega only.
        hmax = 0.0
        for q in range(c_n):
            dist = c_near + (c_far - c_near) * q / max(c_n - 1, 1)
            for r in range(c_nl):
                off = -c_hw + 2.0 * c_hw * r / max(c_nl - 1, 1)
                px = ex - dist * ux + off * lx
                py = ey - dist * uy + off * ly
                if _inside(xlo, ylo, xhi, yhi, px, py):
                    i = int((px - x0) / res)
                    j = int((py - y0) / res)
                    i = min(max(i, 0), nx - 1)
                    j = min(max(j, 0), ny - 1)
                    hmax = max(hmax, z[i, j])
        hcor[k] = hmax


@dataclass
class ScoopProfiles:
    """Paths of N actions on one terrain (the arrays of the kernel; row k is action k).

    Attributes:
        physical: Physical actions ``(N, 7)`` (SI).
        e_xy, b_xy, c_xy: Entry, cutting-start and cutting-end points ``(N, 2)`` [m].
        face_found: Whether the approach line met the face ``(N,)``.
        n_approach, n_cut: Approach and cut segments per path ``(N,)``; frames = n_approach + n_cut + 1.
        s_m: Lip coordinate along the path from b, ``(N, F_max)`` [m] (approach negative).
        edge_z_m: Lip (cutting-edge midpoint) height ``(N, F_max)`` [m].
        machine_pitch_rad, machine_roll_rad: Attitude from the wheel heights ``(N, F_max)`` [rad].
        corridor_height_m: h_cor ``(N,)`` [m].
    """

    physical: np.ndarray
    e_xy: np.ndarray
    b_xy: np.ndarray
    c_xy: np.ndarray
    face_found: np.ndarray
    n_approach: np.ndarray
    n_cut: np.ndarray
    s_m: np.ndarray
    edge_z_m: np.ndarray
    machine_pitch_rad: np.ndarray
    machine_roll_rad: np.ndarray
    corridor_height_m: np.ndarray

    def __len__(self) -> int:
        return int(self.physical.shape[0])

    def frames(self, k: int) -> int:
        return int(self.n_approach[k] + self.n_cut[k] + 1)


def scoop_profiles(
    terrain: HeightGrid,
    actions: np.ndarray,
    anchors_xy: np.ndarray,
    *,
    config: ScoopPathConfig = DEFAULT_CONFIG,
) -> ScoopProfiles:
    """Approach lines, points, edge profiles, attitude and corridor height of N normalized actions.

    Args:
        terrain: Pre-scoop heights (world frame, no NaN).
        actions: Normalized actions ``(N, 7)`` (or ``(7,)``).
        anchors_xy: Face anchor(s) ``(2,)`` or ``(N, 2)`` [m].
        config: Path constants.
    """
    a = np.atleast_2d(np.asarray(actions, dtype=np.float64))
    if a.shape[-1] != ACTION_DIM:
        raise ValueError(f"actions must have shape (N, {ACTION_DIM}), got {a.shape}")
    n = a.shape[0]
    phys = np.ascontiguousarray(to_physical(a))
    anchors = np.ascontiguousarray(np.broadcast_to(np.asarray(anchors_xy, dtype=np.float64), (n, 2)))
    z = np.ascontiguousarray(terrain.z, dtype=np.float64)
    fmax = config.max_frames
    pts = np.empty((n, 3, 2))
    found = np.zeros(n, dtype=np.bool_)
    n_app = np.zeros(n, dtype=np.int64)
    n_cut = np.zeros(n, dtype=np.int64)
    s = np.zeros((n, fmax))
    edge = np.zeros((n, fmax))
    pitch = np.zeros((n, fmax))
    roll = np.zeros((n, fmax))
    hcor = np.zeros(n)
    _profiles_kernel(
        z,
        float(terrain.x0_m),
        float(terrain.y0_m),
        float(terrain.resolution_m),
        anchors,
        phys,
        config.kernel_args(),
        fmax,
        pts,
        found,
        n_app,
        n_cut,
        s,
        edge,
        pitch,
        roll,
        hcor,
    )
    return ScoopProfiles(
        phys, pts[:, 0], pts[:, 1], pts[:, 2], found, n_app, n_cut, s, edge, pitch, roll, hcor
    )


@dataclass
class ScoopPath:
    """The path of one action: its points, edge profile, machine attitude and bucket trajectory.

    Attributes:
        physical: Physical action (SI), ``(7,)``.
        heading_rad: Approach heading psi [rad].
        e_xy, b_xy, c_xy: Entry, cutting-start and cutting-end points [m].
        face_found: Whether the approach line met the face.
        s_m: Lip coordinate along the path from b for the approach and cut frames [m].
        edge_z_m: Lip height at those frames [m].
        machine_pitch_rad, machine_roll_rad: Machine attitude at those frames [rad].
        corridor_height_m: h_cor [m].
        trajectory: The time-stamped :class:`BucketTrajectory` (approach, cut, curl, lift).
    """

    physical: np.ndarray
    heading_rad: float
    e_xy: np.ndarray
    b_xy: np.ndarray
    c_xy: np.ndarray
    face_found: bool
    s_m: np.ndarray
    edge_z_m: np.ndarray
    machine_pitch_rad: np.ndarray
    machine_roll_rad: np.ndarray
    corridor_height_m: float
    trajectory: BucketTrajectory = field(repr=False)

    @property
    def n_approach(self) -> int:
        """Index of the frame at b (frames 0..n_approach are the approach)."""
        return int(np.searchsorted(self.s_m, 0.0))

    @property
    def direction(self) -> np.ndarray:
        return np.array([math.cos(self.heading_rad), math.sin(self.heading_rad)])


def path_from_profiles(
    profiles: ScoopProfiles, k: int, *, config: ScoopPathConfig = DEFAULT_CONFIG
) -> ScoopPath:
    """Row ``k`` of ``profiles`` as a :class:`ScoopPath` with its full bucket trajectory."""
    q = profiles.physical[k]
    psi, speed, kappa = float(q[0]), float(q[5]), float(q[6])
    nf = profiles.frames(k)
    na = int(profiles.n_approach[k])
    s = profiles.s_m[k, :nf].copy()
    zed = profiles.edge_z_m[k, :nf].copy()
    mp = profiles.machine_pitch_rad[k, :nf].copy()
    mr = profiles.machine_roll_rad[k, :nf].copy()
    u = np.array([math.cos(psi), math.sin(psi)])
    b = profiles.b_xy[k]
    xy = b[None, :] + s[:, None] * u[None, :]
    # Time: approach then cut at their speeds.
    ds = np.diff(s, prepend=s[0])
    v = np.where(np.arange(nf) <= na, config.approach_speed_m_s, config.cut_speed_m_s) * speed
    t = np.cumsum(ds / v)
    # The bucket is held level with the machine frame while crowding (pitch = machine pitch, positive
    # lip down); the curl then tilts it back.
    pitch = mp.copy()
    # Curl about the hinge: the lip rotates nose-up by kappa (pitch decreases by kappa).
    hx, hz = config.hinge_xz_m
    lip_c = np.array([xy[-1, 0], xy[-1, 1], zed[-1]])
    p_c = pitch[-1]
    alpha = np.linspace(0.0, kappa, config.curl_frames + 1)[1:]
    # Lip relative to the hinge in the bucket's path frame, rotated nose-up by alpha in the vertical
    # plane of the heading.
    rx, rz = -hx, -hz
    fwd = np.cos(alpha) * rx - np.sin(alpha) * rz
    up = np.sin(alpha) * rx + np.cos(alpha) * rz
    curl_xyz = np.empty((config.curl_frames, 3))
    curl_xyz[:, 0] = lip_c[0] + (fwd - rx) * u[0]
    curl_xyz[:, 1] = lip_c[1] + (fwd - rx) * u[1]
    curl_xyz[:, 2] = lip_c[2] + (up - rz)
    curl_pitch = p_c - alpha
    curl_t = t[-1] + config.curl_time_s * np.arange(1, config.curl_frames + 1) / config.curl_frames
    # Lift while reversing.
    w = np.arange(1, config.lift_frames + 1) / config.lift_frames
    top = curl_xyz[-1]
    lift_xyz = np.empty((config.lift_frames, 3))
    lift_xyz[:, 0] = top[0] - config.lift_reverse_m * w * u[0]
    lift_xyz[:, 1] = top[1] - config.lift_reverse_m * w * u[1]
    lift_xyz[:, 2] = top[2] + config.lift_height_m * w
    lift_t = curl_t[-1] + config.lift_time_s * w
    n_total = nf + config.curl_frames + config.lift_frames
    lip = np.empty((n_total, 3))
    lip[:nf, :2] = xy
    lip[:nf, 2] = zed
    lip[nf : nf + config.curl_frames] = curl_xyz
    lip[nf + config.curl_frames :] = lift_xyz
    phase = np.empty(n_total, dtype=np.uint8)
    phase[: na + 1] = PHASE_APPROACH
    phase[na + 1 : nf] = PHASE_CUT
    phase[nf : nf + config.curl_frames] = PHASE_CURL
    phase[nf + config.curl_frames :] = PHASE_LIFT
    roll = np.concatenate([mr, np.full(config.curl_frames + config.lift_frames, mr[-1])])
    pitch_all = np.concatenate([pitch, curl_pitch, np.full(config.lift_frames, curl_pitch[-1])])
    traj = BucketTrajectory(
        t_s=np.concatenate([t, curl_t, lift_t]),
        lip_xyz=lip,
        heading_rad=np.full(n_total, psi),
        pitch_rad=pitch_all,
        roll_rad=roll,
        phase=phase,
        source="scoop_path",
    ).resampled(spacing_m=config.spacing_m)  # climbing, curl and lift: keep 3-D steps <= spacing
    return ScoopPath(
        physical=q.copy(),
        heading_rad=psi,
        e_xy=profiles.e_xy[k].copy(),
        b_xy=b.copy(),
        c_xy=profiles.c_xy[k].copy(),
        face_found=bool(profiles.face_found[k]),
        s_m=s,
        edge_z_m=zed,
        machine_pitch_rad=mp,
        machine_roll_rad=mr,
        corridor_height_m=float(profiles.corridor_height_m[k]),
        trajectory=traj,
    )


def scoop_path(
    terrain: HeightGrid,
    action: np.ndarray,
    *,
    anchor_xy: np.ndarray,
    bucket: Bucket = DEFAULT_BUCKET,
    config: ScoopPathConfig = DEFAULT_CONFIG,
) -> ScoopPath:
    """The deterministic path of one normalized action on ``terrain`` from the face anchor ``anchor_xy``.

    ``bucket`` is accepted so every domain calls the generator the same way; the lip path does not
    depend on the bucket's shape (the cutting edge is the lip), only the domain's cut does.
    """
    del bucket
    return path_from_profiles(scoop_profiles(terrain, action, anchor_xy, config=config), 0, config=config)


def corridor_height(
    terrain: HeightGrid, e_xy: np.ndarray, heading_rad: float, *, config: ScoopPathConfig = DEFAULT_CONFIG
) -> float:
    """h_cor: the highest terrain 6-11 m behind ``e_xy`` over +-1.65 m about the heading (grid cells only)."""
    u = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    left = np.array([-u[1], u[0]])
    d = np.linspace(config.corridor_near_m, config.corridor_far_m, config.corridor_samples)
    off = np.linspace(
        -config.corridor_half_width_m, config.corridor_half_width_m, config.corridor_lateral_samples
    )
    p = np.asarray(e_xy, float)[None, None] - d[:, None, None] * u + off[None, :, None] * left
    nx, ny = terrain.shape
    x1, y1 = terrain.x0_m + nx * terrain.resolution_m, terrain.y0_m + ny * terrain.resolution_m
    inside = (p[..., 0] >= terrain.x0_m) & (p[..., 0] <= x1) & (p[..., 1] >= terrain.y0_m) & (p[..., 1] <= y1)
    if not inside.any():
        return 0.0
    i, j = terrain.index_of(p[..., 0][inside], p[..., 1][inside])
    return float(max(0.0, terrain.z[np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)].max()))
