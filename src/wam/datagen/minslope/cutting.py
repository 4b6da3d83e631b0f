"""The bucket's cut through a height field: what it cuts, loads, pushes, spills, and what it costs.

Given a :class:`wam.geometry.scoop_path.ScoopPath` on the pre-scoop terrain:

* **Cut.** Every cell whose centre lies in the strip the cutting edge sweeps (from e to c, the edge's
  width across) is cut down to the edge height there (the edge tilts with the machine's roll and
  never goes below ground). The cut volume is binned along the path, so filling is integrated in
  the order the lip meets the material. While the bucket passes, the walls of the slot stand
  vertical: that is the short time for which cohesion (and friction) hold a steeper face; the
  avalanche to the repose angle runs after the lift (:mod:`wam.datagen.minslope.relax`).
* **Fill.** A fraction of each bin enters the bucket: the material's ``eta`` (material, wall friction
  and speed, see :meth:`Material.fill_efficiency`) scaled by the layer depth d as
  ``d / (d + d_half)`` (normalised at ``d_ref``: thin skims push more aside than they load), until
  the bucket holds its repose-angle heap (struck volume plus
  the 2:1 heap scaled to the material's repose slope). The rest is pushed: ``side_fraction`` of it
  spills over the side plates into berms beside the slot, the remainder is bulldozed ahead of the lip.
  A full bucket bulldozes everything it cuts.
* **Spill at lift.** A full curl (``full_heap_curl_rad``) keeps the material's largest fill factor
  of the heaped capacity C (:attr:`Material.max_fill_factor`: 1.1 C for sand, 0.95 C for gravel, from
  the handbooks), or the repose-angle heap if that is smaller; the smallest curl keeps the struck
  volume plus ``heap_retained_at_min_curl`` of the 2:1 heap, and curls between keep a share in
  proportion. Never more than the rated payload. The excess falls in front of the lip. The loaded
  volume leaves the workspace (it is dumped elsewhere).
* **Cost.** Draft force per bin: Rankine passive resistance of the cut layer with wall friction,
  ``W (0.5 gamma d^2 Kp + 2 c d sqrt(Kp)) (1 + tan delta)`` (the cohesionless FEE grows with d^2,
  cohesion with d), plus sliding the load up the bucket floor, bulldozing the pushed berm, the
  momentum flux of the entering material with velocity drag, rolling resistance and grade. Drive
  energy integrates it over the path. Slip follows the exponential traction curve
  ``tau = 1 - exp(-i / K)`` (Janosi-Hanamoto) with ``tau = F / (mu N)``.

Mass bookkeeping is exact: cut volume = loaded + deposited; deposits are shared over in-grid cells.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from wam.datagen.minslope.materials import Material
from wam.geometry.bucket import Bucket
from wam.geometry.edge_strip import strip_box, strip_cut
from wam.geometry.grid import HeightGrid
from wam.geometry.scoop_path import ScoopPath

__all__ = ["CutResult", "LoaderSpec", "carry_limits_m3", "execute_cut"]

_G = 9.81


@dataclass(frozen=True)
class LoaderSpec:
    """The machine behind the bucket (a 30 t class loader with a 6 m^3 bucket; SI units).

    Attributes:
        mass_kg: Operating mass [kg].
        rolling_resistance: Rolling resistance coefficient on the pile floor [-].
        traction_coefficient: Peak tyre traction coefficient mu [-].
        slip_modulus: Shear-deformation modulus K of the traction curve [-].
        rated_payload_kg: Rated payload; the carried load never exceeds it [kg].
        side_fraction: Part of the material not entering the bucket that spills to the sides [-].
        side_berm_width_m: Width of each side berm next to the slot [m].
        ahead_length_m: Length of the bulldozed berm ahead of the cut end [m].
        spill_length_m: Length over which lift spill falls, ending just past c [m].
        full_heap_curl_rad: Curl angle at which the whole 2:1 heap stays in the bucket [rad].
        min_curl_rad: Smallest curl angle of the action range [rad].
        heap_retained_at_min_curl: Part of the 2:1 heap retained at ``min_curl_rad`` [-].
        fill_depth_ref_m: Layer depth at which the fill efficiency is the material's eta [m].
        fill_depth_half_m: Depth scale of the fill efficiency's rise, ``d / (d + d_half)`` [m].
    """

    mass_kg: float = 30_000.0
    rolling_resistance: float = 0.03
    traction_coefficient: float = 0.6
    slip_modulus: float = 0.12
    rated_payload_kg: float = 12_500.0
    side_fraction: float = 0.35
    side_berm_width_m: float = 0.8
    ahead_length_m: float = 1.2
    spill_length_m: float = 1.4
    full_heap_curl_rad: float = math.radians(52.0)
    min_curl_rad: float = math.radians(44.0)
    heap_retained_at_min_curl: float = 0.6
    fill_depth_ref_m: float = 0.45
    fill_depth_half_m: float = 0.3


@functools.lru_cache(maxsize=64)
def _capacities(bucket: Bucket) -> tuple[float, float, float]:
    # The bucket's capacities come from its polygon profile: compute them once per bucket.
    return bucket.struck_capacity_m3, bucket.heap_capacity_m3, bucket.heaped_capacity_m3


def carry_limits_m3(bucket: Bucket, material: Material, loader: LoaderSpec, curl_rad):
    """(most the bucket carries while crowding, most it keeps after lift) [m^3].

    While crowding, the heap stands at the material's repose angle; after lift the bucket keeps, from
    the smallest curl to a full one, from the struck volume plus the retained part of the 2:1 heap up
    to the material's largest fill factor of the heaped capacity (at most the repose-angle heap),
    capped by the rated payload.
    ``curl_rad`` may be a float (floats back) or an array of candidates (the kept volume comes back as
    an array).
    """
    struck, heap, heaped = _capacities(bucket)
    push = struck + heap * math.tan(material.repose_angle_rad) / 0.5
    full = min(material.max_fill_factor * heaped, push)
    span = max(loader.full_heap_curl_rad - loader.min_curl_rad, 1e-9)
    curl = np.asarray(curl_rad, dtype=np.float64)
    w = np.minimum(np.maximum((curl - loader.min_curl_rad) / span, 0.0), 1.0)
    least = min(struck + heap * loader.heap_retained_at_min_curl, full)
    payload = loader.rated_payload_kg / material.bulk_density_kg_m3
    retain = np.minimum(least + (full - least) * w, payload)
    return push, (float(retain) if retain.ndim == 0 else retain)


@nb.njit(cache=True)
def _deposit(z, x0, y0, res, bx, by, ux, uy, s0, s1, l_in, l_out, volume):  # pragma: no cover - numba
    """Spread ``volume`` evenly over in-grid cells with s in [s0, s1] and l_in <= |l| <= l_out.

    Returns the volume actually placed (0 if no cell qualifies, so the caller can fall back)."""
    if volume <= 0.0:
        return 0.0
    nx, ny = z.shape
    i0, i1, j0, j1 = strip_box(nx, ny, x0, y0, res, bx, by, ux, uy, s0, s1, l_out)
    count = 0
    dh = 0.0
    for p in range(2):
        for i in range(i0, i1 + 1):
            cx = x0 + (i + 0.5) * res - bx
            for j in range(j0, j1 + 1):
                cy = y0 + (j + 0.5) * res - by
                s = cx * ux + cy * uy
                if s < s0 or s > s1:
                    continue
                al = abs(-cx * uy + cy * ux)
                if al < l_in or al > l_out:
                    continue
                if p == 0:
                    count += 1
                else:
                    z[i, j] += dh
        if p == 0:
            if count == 0:
                return 0.0
            dh = volume / (count * res * res)
    return dh * count * res * res


@dataclass
class CutResult:
    """Outcome of one executed cut (volumes in m^3, before relaxation).

    Attributes:
        cut_m3: Volume removed from the terrain by the edge.
        loaded_m3: Volume in the bucket after lift (leaves the workspace), V_t.
        pushed_ahead_m3, pushed_side_m3, spilled_m3: Volumes put back on the terrain.
        drive_energy_j: Traction energy over approach and cut [J].
        max_slip: Largest wheel slip ratio [-].
        max_draft_n: Largest draft force [N].
        fill_efficiency: eta used [-].
        touched_box: (i0, i1, j0, j1) cell box covering every change (relaxation seeds).
    """

    cut_m3: float
    loaded_m3: float
    pushed_ahead_m3: float
    pushed_side_m3: float
    spilled_m3: float
    drive_energy_j: float
    max_slip: float
    max_draft_n: float
    fill_efficiency: float
    touched_box: tuple[int, int, int, int]


@nb.njit(cache=True)
def _fill_and_force(
    bin_vol,
    s_prof,
    pitch_prof,
    nf,
    n_app,
    width,
    eta,
    cap_push,
    rho,
    cohesion,
    phi,
    delta,
    drag,
    cut_speed,
    approach_speed,
    side_fraction,
    mass,
    crr,
    mu,
    slip_k,
    depth_ref,
    depth_half,
):  # pragma: no cover
    g = 9.81
    gamma = rho * g
    kp = math.tan(math.pi / 4 + 0.5 * phi) ** 2
    sq = math.sqrt(kp)
    content = 0.0
    ahead = 0.0
    side = 0.0
    energy = 0.0
    max_slip = 0.0
    max_f = 0.0
    for f in range(nf - 1):
        ds = s_prof[f + 1] - s_prof[f]
        dv = bin_vol[f]
        # Layer depth from three bins: cells (0.2 m) are coarser than bins (0.1 m), so single
        # bins alias between empty and doubly full.
        lo = max(f - 1, 0)
        hi = min(f + 1, nf - 2)
        span = s_prof[hi + 1] - s_prof[lo]
        vol3 = 0.0
        for q in range(lo, hi + 1):
            vol3 += bin_vol[q]
        d = vol3 / (width * span) if span > 0.0 else 0.0
        # A thin layer does not build the wedge in front of the lip that drives material up the
        # floor; it rolls aside or ahead. Efficiency rises with depth, eta at d_ref.
        depth_factor = (d / (d + depth_half)) * ((depth_ref + depth_half) / depth_ref) if d > 0.0 else 0.0
        into = min(min(eta * depth_factor, 1.0) * dv, max(cap_push - content, 0.0))
        content += into
        rest = dv - into
        side += side_fraction * rest
        ahead += (1.0 - side_fraction) * rest
        v = cut_speed if f >= n_app else approach_speed
        f_cut = width * (0.5 * gamma * d * d * kp + 2.0 * cohesion * d * sq) * (1.0 + math.tan(delta))
        f_fill = math.tan(delta) * content * gamma
        f_push = math.tan(phi) * ahead * gamma
        f_inertia = rho * width * d * v * v * (1.0 + drag)
        m_tot = mass + content * rho
        p = pitch_prof[f]
        f_roll = crr * m_tot * g * math.cos(p)
        f_grade = -m_tot * g * math.sin(p)  # nose-up (negative pitch) climbs
        force = f_cut + f_fill + f_push + f_inertia + f_roll + f_grade
        if force < 0.0:
            force = 0.0
        energy += force * ds
        max_f = max(max_f, force)
        tau = force / (mu * m_tot * g * math.cos(p))
        slip = 1.0 if tau >= 1.0 else min(1.0, -slip_k * math.log(1.0 - tau))
        max_slip = max(max_slip, slip)
    return content, ahead, side, energy, max_slip, max_f


def execute_cut(
    z: np.ndarray,
    path: ScoopPath,
    *,
    terrain: HeightGrid,
    material: Material,
    bucket: Bucket,
    loader: LoaderSpec,
    approach_speed_m_s: float,
    cut_speed_m_s: float,
) -> CutResult:
    """Apply the cut of ``path`` to the heights ``z`` (float64, modified in place; ``terrain`` gives the
    grid placement) and put pushed and spilled material back. No relaxation here."""
    x0, y0, res = float(terrain.x0_m), float(terrain.y0_m), float(terrain.resolution_m)
    psi = path.heading_rad
    ux, uy = math.cos(psi), math.sin(psi)
    bx, by = float(path.b_xy[0]), float(path.b_xy[1])
    s = np.ascontiguousarray(path.s_m)
    nf = s.shape[0]
    half_w = 0.5 * bucket.outer_width_m
    bins = np.zeros(max(nf - 1, 1))
    cut = strip_cut(
        z,
        x0,
        y0,
        res,
        bx,
        by,
        ux,
        uy,
        s,
        np.ascontiguousarray(path.edge_z_m),
        np.tan(path.machine_roll_rad),
        nf,
        half_w,
        True,
        bins,
    )
    speed, curl = float(path.physical[5]), float(path.physical[6])
    eta = material.fill_efficiency(speed)
    cap_push, retain = carry_limits_m3(bucket, material, loader, curl)
    n_app = path.n_approach
    content, ahead, side, energy, max_slip, max_f = _fill_and_force(
        bins,
        s,
        np.ascontiguousarray(path.machine_pitch_rad),
        nf,
        n_app,
        bucket.outer_width_m,
        eta,
        cap_push,
        material.bulk_density_kg_m3,
        material.cohesion_pa,
        material.internal_friction_rad,
        material.wall_friction_rad,
        material.velocity_drag,
        cut_speed_m_s * speed,
        approach_speed_m_s * speed,
        loader.side_fraction,
        loader.mass_kg,
        loader.rolling_resistance,
        loader.traction_coefficient,
        loader.slip_modulus,
        loader.fill_depth_ref_m,
        loader.fill_depth_half_m,
    )
    loaded = min(content, retain)
    spilled = content - loaded
    length = float(s[-1])
    # Put material back; anything that finds no in-grid cell goes into the slot itself.
    fallback = 0.0
    placed = _deposit(
        z, x0, y0, res, bx, by, ux, uy, length, length + loader.ahead_length_m, 0.0, half_w, ahead
    )
    fallback += ahead - placed
    placed = _deposit(
        z, x0, y0, res, bx, by, ux, uy, 0.0, length, half_w, half_w + loader.side_berm_width_m, side
    )
    fallback += side - placed
    placed = _deposit(
        z, x0, y0, res, bx, by, ux, uy, length - loader.spill_length_m, length + 0.2, 0.0, half_w, spilled
    )
    fallback += spilled - placed
    if fallback > 0.0:
        placed = _deposit(z, x0, y0, res, bx, by, ux, uy, float(s[0]), length, 0.0, half_w, fallback)
        if abs(placed - fallback) > 1e-9 * max(fallback, 1.0):
            # Cannot happen: material only comes from cut cells, which lie in the grid.
            raise RuntimeError("pushed material found no cell to land on")
    reach = half_w + loader.side_berm_width_m + 2 * res
    nx, ny = z.shape
    box = strip_box(
        nx,
        ny,
        x0,
        y0,
        res,
        bx,
        by,
        ux,
        uy,
        float(s[0]) - 2 * res,
        length + loader.ahead_length_m + 2 * res,
        reach,
    )
    return CutResult(
        cut_m3=float(cut),
        loaded_m3=float(loaded),
        pushed_ahead_m3=float(ahead),
        pushed_side_m3=float(side),
        spilled_m3=float(spilled),
        drive_energy_j=float(energy),
        max_slip=float(max_slip),
        max_draft_n=float(max_f),
        fill_efficiency=float(eta),
        touched_box=tuple(int(v) for v in box),
    )
