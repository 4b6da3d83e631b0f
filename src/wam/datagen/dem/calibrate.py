"""Repose angle and packing fraction of the DEM presets: ``python -m wam.datagen.dem.calibrate``.

Protocol (docs/dem.md): ``--spheres`` spheres are poured onto the ground, a batch of nine (a 3 x 3
patch) every 0.35 s, each batch released three radii above the heap's current top, so the heap
grows by avalanches on its flanks like a stockpile under a conveyor. After the last batch the heap
settles until it is at rest, i.e. every sphere is slower than ``--rest-speed`` (or ``--max-time``
runs out, which the table says). Then

* the repose angle is the slope of a straight line fitted to the top-surface heights against the
  distance from the pile's axis, over the flank between 20 % and 80 % of the pile's height; one
  heap stands 1-3 degrees off the mean, so ``--heaps`` heaps (seeds 0, 1, ...) are averaged;
* packing is a solid fraction sampled on a lattice of points (:func:`solid_fraction`): in a core
  cylinder of each heap (radius 0.3 of the flank's foot, from 3 radii above the ground to 3 radii
  below the surface there), and in the interior of a settled 3 m x 3 m box filled 2 m high between
  walls; the box's solid volume over the volume under its top-surface map (``z + r`` per 0.2 m
  cell) is the fraction a scanner's map of the bed sees.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from wam.geometry.grid import GridSpec, HeightGrid

from .materials import DEM_PRESETS, DemMaterial

__all__ = ["CALIBRATION_HEAPS", "CALIBRATION_RADIUS_M", "CALIBRATION_SPHERES", "bulk_packing", "calibrate",
           "main", "measure", "solid_fraction"]

# The calibration of docs/dem.md (and of ``wam check physics``): heaps of 600 spheres of radius
# 0.15 m, seeds 0 .. n - 1 per preset. Moist sand's heaps scatter most (33-42 degrees: cohesion
# clumps the spheres), so it is averaged over twelve.
CALIBRATION_RADIUS_M = 0.15
CALIBRATION_SPHERES = 600
CALIBRATION_HEAPS = {"dry_sand": 6, "gravel": 6, "iron_ore_fines": 6, "moist_sand": 12}


def solid_fraction(points: np.ndarray, radii: np.ndarray, samples: np.ndarray) -> float:
    """Share of ``samples`` (points, ``(M, 3)``) that lie inside a sphere: the solid fraction there.

    A regular lattice of samples much finer than the spheres measures the packing of a region
    without the bias of counting whole spheres by their centres at its boundary.
    """
    from scipy.spatial import cKDTree

    if len(samples) == 0:
        return float("nan")
    k = min(8, len(points))
    d, j = cKDTree(points).query(samples, k=k)
    d, j = d.reshape(len(samples), k), j.reshape(len(samples), k)
    return float(np.mean((d < radii[j]).any(axis=1)))


def _lattice(lo: np.ndarray, hi: np.ndarray, step_m: float) -> np.ndarray:
    axes = [np.arange(a + 0.5 * step_m, b, step_m) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def bulk_packing(material: DemMaterial, *, radius_m: float, device: str = "cpu", seed: int = 0) -> dict:
    """Packing of a settled 3 m x 3 m box of spheres filled 2 m high between walls.

    Returns ``interior``, the solid fraction of the bed away from its boundaries (two radii from the
    walls and the ground, three below the lowest top surface, where a wall orders the spheres into
    layers), and ``map``, the solid volume over the volume under the top-surface map (``z + r`` per
    0.2 m cell), the fraction a scanner's map of the bed sees.
    """
    from .scene import DemScene
    from .scoop import particle_surface

    r = radius_m
    box = HeightGrid(np.full((15, 15), 2.0), 0.0, 0.0, 0.2)
    scene = DemScene([box], material=material, radius_m=r, device=device, seed=seed, walls=True)
    scene.settle(max_time_s=4.0, speed_m_s=0.02)
    pts, rad = scene.positions(0), scene.radii(0)
    top = particle_surface(pts, rad, box)
    solid = float((4.0 / 3.0 * math.pi * rad**3).sum())
    z_top = float(np.percentile(np.nan_to_num(top.z), 10))  # a cell by a wall may hold no centre
    samples = _lattice(np.array([2.0 * r, 2.0 * r, 2.0 * r]), np.array([3.0 - 2.0 * r, 3.0 - 2.0 * r,
                       z_top - 3.0 * r]), 0.2 * r)
    return {"interior": solid_fraction(pts, rad, samples), "map": solid / float(np.nansum(top.z) * 0.2**2)}


def measure(material: DemMaterial, *, radius_m: float, spheres: int, device: str = "cpu",
            rest_speed_m_s: float = 0.02, max_time_s: float = 12.0, seed: int = 0) -> dict:
    """Pour one heap of ``material`` and measure it at rest; returns the row of the table."""
    from .scene import DemScene
    from .scoop import particle_surface

    r = radius_m
    batch = 9
    spacing = 2.4 * r
    patch = np.array([(i * spacing, j * spacing, 0.0) for i in (-1, 0, 1) for j in (-1, 0, 1)])
    reach = 3.0 * (spheres * 4.19 * r**3 / 0.6) ** (1 / 3)  # a generous heap radius [m]
    cells = 2 * math.ceil(reach / r)
    floor = HeightGrid(np.zeros((cells, cells)), -0.5 * cells * r, -0.5 * cells * r, r)
    start = np.tile(patch, (math.ceil(spheres / batch), 1))[:spheres] + np.array([0.0, 0.0, 1.0])
    scene = DemScene([floor], material=material, radius_m=r, device=device, seed=seed, walls=False,
                     particles=[start])
    active = np.zeros(scene.particle_count, np.int32)
    scene.active.assign(active)
    off = scene.envs[0].offset
    t0 = time.perf_counter()
    every = max(1, round(0.35 / scene.dt_s))  # the last batch has landed
    rng = np.random.default_rng(seed)
    for b0 in range(0, spheres, batch):
        pts = scene.positions(0, active_only=False)
        on = active != 0
        near = on & (np.hypot(pts[:, 0], pts[:, 1]) < 2.0 * spacing)
        top = float(pts[near, 2].max()) if near.any() else 0.0
        x = scene.x.numpy()
        # A random shift per batch: batches dropped on one spot stack into balanced columns.
        shift = np.append(rng.uniform(-0.5 * r, 0.5 * r, 2), top + 3.0 * r)
        x[b0:b0 + batch] = patch[:min(batch, spheres - b0)] + off + shift
        scene.x.assign(x)
        active[b0:b0 + batch] = 1
        scene.active.assign(active)
        scene._host_cache.clear()
        scene.step(every)
    poured = scene.sim_time_s
    settled = scene.settle(max_time_s=max_time_s, speed_m_s=rest_speed_m_s, min_time_s=0.5)
    wall = time.perf_counter() - t0
    speed = float(scene.max_speeds_m_s().max())
    pts, rad = scene.positions(0), scene.radii(0)
    top = particle_surface(pts, rad, GridSpec.of(floor))
    centre = pts[:, :2].mean(axis=0)
    nx, ny = top.shape
    cx = top.x0_m + (np.arange(nx) + 0.5) * r
    cy = top.y0_m + (np.arange(ny) + 0.5) * r
    rho = np.hypot(cx[:, None] - centre[0], cy[None, :] - centre[1]).ravel()
    h = np.nan_to_num(top.z).ravel()
    peak = float(np.percentile(h[rho < 2.0 * r], 50)) if (rho < 2.0 * r).any() else float(h.max())
    band = (h > 0.2 * peak) & (h < 0.8 * peak)
    slope = np.polyfit(rho[band], h[band], 1)[0] if band.sum() > 3 else float("nan")
    foot = float(rho[h > 0.2 * peak].max()) if (h > 0.2 * peak).any() else 0.0
    core_r = 0.3 * foot
    z_lo, z_hi = 3.0 * r, peak - 3.0 * r - core_r * abs(slope)
    lo = np.array([centre[0] - core_r, centre[1] - core_r, z_lo])
    samples = _lattice(lo, lo + np.array([2.0 * core_r, 2.0 * core_r, max(z_hi - z_lo, 0.0)]), 0.2 * r)
    samples = samples[np.hypot(samples[:, 0] - centre[0], samples[:, 1] - centre[1]) < core_r]
    packing = solid_fraction(pts, rad, samples)
    return {"material": material.name, "nominal_deg": material.nominal_repose_deg,
            "repose_deg": math.degrees(math.atan(-slope)), "packing": packing, "spheres": spheres,
            "height_m": peak, "settle_s": poured + settled, "max_speed_m_s": speed,
            "at_rest": speed < rest_speed_m_s, "friction": material.friction,
            "rolling_friction": material.rolling_friction, "wall_s": wall}


def calibrate(material: DemMaterial, *, radius_m: float, spheres: int, heaps: int, device: str = "cpu",
              rest_speed_m_s: float = 0.02, max_time_s: float = 12.0) -> dict:
    """One preset's row: ``heaps`` heaps (seeds 0 .. heaps - 1) and the settled box."""
    rows = [measure(material, radius_m=radius_m, spheres=spheres, device=device,
                    rest_speed_m_s=rest_speed_m_s, max_time_s=max_time_s, seed=k) for k in range(heaps)]
    angles = np.array([row["repose_deg"] for row in rows])
    return {"material": material.name, "nominal_deg": material.nominal_repose_deg,
            "repose_deg": float(angles.mean()), "repose_each_deg": angles.tolist(),
            "heap_packing": float(np.mean([row["packing"] for row in rows])),
            "box": bulk_packing(material, radius_m=radius_m, device=device),
            "at_rest": all(row["at_rest"] for row in rows),
            "max_speed_m_s": max(row["max_speed_m_s"] for row in rows),
            "settle_s": max(row["settle_s"] for row in rows), "wall_s": sum(row["wall_s"] for row in rows)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wam.datagen.dem.calibrate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="*", default=list(DEM_PRESETS), help="preset names")
    parser.add_argument("--radius", type=float, default=CALIBRATION_RADIUS_M, help="mean sphere radius [m]")
    parser.add_argument("--spheres", type=int, default=CALIBRATION_SPHERES, help="spheres poured per heap")
    parser.add_argument("--heaps", type=int, default=None,
                        help="heaps per preset (seeds 0, 1, ...), averaged (default: the calibration's, "
                             "6, moist sand 12)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--rest-speed", type=float, default=0.02, help="at rest: every sphere slower [m/s]")
    parser.add_argument("--max-time", type=float, default=12.0, help="longest slump [s]")
    parser.add_argument("--friction", type=float, default=None, help="override the presets' friction")
    parser.add_argument("--rolling", type=float, default=None, help="override the presets' rolling friction")
    args = parser.parse_args(argv)
    print("| preset | nominal [deg] | repose, mean [deg] | each heap [deg] | heap packing | box packing "
          "| box map fraction | at rest (max speed) | friction / rolling | cohesion [Pa] | wall [s] |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in args.presets:
        mat = DEM_PRESETS[name]
        changes = {k: v for k, v in (("friction", args.friction), ("rolling_friction", args.rolling))
                   if v is not None}
        mat = mat.with_(**changes)
        heaps = args.heaps if args.heaps is not None else CALIBRATION_HEAPS[name]
        row = calibrate(mat, radius_m=args.radius, spheres=args.spheres, heaps=heaps, device=args.device,
                        rest_speed_m_s=args.rest_speed, max_time_s=args.max_time)
        each = ", ".join(f"{a:.1f}" for a in row["repose_each_deg"])
        print(f"| {name} | {row['nominal_deg']:.0f} | {row['repose_deg']:.1f} | {each} "
              f"| {row['heap_packing']:.3f} | {row['box']['interior']:.3f} | {row['box']['map']:.3f} "
              f"| {'yes' if row['at_rest'] else 'no'} ({row['max_speed_m_s']:.4f} m/s) "
              f"| {mat.friction:.2f} / {mat.rolling_friction:.2f} | {mat.cohesion_pa:.0f} "
              f"| {row['wall_s']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
