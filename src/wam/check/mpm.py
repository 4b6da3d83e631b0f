"""Newton MPM's physical checks that run on the CPU: the repose angle at rest of cones built steeper
than each preset, particle and mass bookkeeping of a scoop, and label closure (the post-scoop map's
volume drop against the loaded volume); see :mod:`wam.check.physics`.

Repose: a 3 m cone built with a 45-degree flank (steeper than every preset) slumps until every
particle is slower than 0.03 m/s or 8 s have passed (:func:`wam.datagen.mpm.calibrate.measure_repose_angle`);
it passes when it is at rest within 3 degrees of the preset's angle. Scoop: a bench of dry sand
with a 34-degree face and one 3 m, 0.48 m deep cut into it, with section walls on the sides where
material meets the map's edge, beside the same pile with the same path 3 m up (the settling alone),
at a particle spacing of 0.25 m (small) or 0.2 m (full), with the ``COARSE`` solver settings on
Warp's CPU device.
"""

from __future__ import annotations

import math

import numpy as np

from wam.check.physics import CheckRow, register

__all__ = ["bench_scoop"]

DOMAIN = "mpm"
REPOSE_TOLERANCE_DEG = 3.0
BENCH_SETTLE_S = 3.0  # longest settle before and after the scoop [s]
MAP_RESOLUTION_M = 0.2  # the samples' map cells


def bench_scoop(spacing_m: float, *, settle_s: float = BENCH_SETTLE_S, seed: int = 3):
    """(scene, [cut outcome, air outcome], active particles before, pre-scoop positions of pile 0) of
    one cut into a 6 m x 5 m bench (1 m high, walled on its three full sides), beside the same pile
    with the same path 3 m higher (the settling alone)."""
    from wam.datagen.minslope.materials import MATERIALS
    from wam.datagen.mpm.materials import mpm_material
    from wam.datagen.mpm.scene import MpmScene
    from wam.datagen.mpm.scoop import run_scoops
    from wam.datagen.mpm.settings import COARSE
    from wam.datagen.particle_piles import trim_approach
    from wam.geometry.bucket import Bucket
    from wam.geometry.grid import HeightGrid
    from wam.geometry.scoop_path import scoop_path
    from wam.geometry.trajectory import BucketTrajectory

    res = MAP_RESOLUTION_M
    xs = (np.arange(round(6.0 / res)) + 0.5) * res
    z = np.clip(math.tan(math.radians(34.0)) * (4.0 - xs), 0.0, 1.0)[:, None] * np.ones((1, round(5.0 / res)))
    terrain = HeightGrid(z, 0.0, 0.0, res)
    a = np.zeros(7)
    a[3], a[4] = -0.5, 0.6  # 3 m cut, 0.48 m deep
    cut = trim_approach(scoop_path(terrain, a, anchor_xy=np.array([4.0, 2.5])).trajectory)
    air = BucketTrajectory(
        cut.t_s,
        cut.lip_xyz + np.array([0.0, 0.0, 3.0]),
        cut.heading_rad,
        cut.pitch_rad,
        cut.roll_rad,
        cut.phase,
    )
    scene = MpmScene(
        [terrain, terrain],
        material=mpm_material(MATERIALS["dry_sand"]),
        settings=COARSE.with_(spacing_m=spacing_m),
        bucket=Bucket(),
        seed=seed,
        walls=True,  # as the generator's pile sections: a bench edge at the map's edge stays put
    )
    scene.settle(max_time_s=settle_s)
    count0 = int(scene.active_mask(0).sum())
    before = scene.positions(0, active_only=False).copy(), scene.active_mask(0).copy()
    outcomes = run_scoops(scene, [cut, air], [terrain, terrain], settle_s=settle_s)
    return scene, outcomes, count0, before


def _volume_m3(grid) -> float:
    return float(np.nansum(grid.z)) * grid.cell_area_m2


def _drop_m3(oc) -> float:
    return _volume_m3(oc.pre) - _volume_m3(oc.post)


def _top_surface_m3(points: np.ndarray, spacing_m: float, grid) -> float:
    from wam.geometry.raster import rasterize_top_surface

    return _volume_m3(rasterize_top_surface(points, 0.5 * spacing_m, grid, empty_is_ground=True))


@register(DOMAIN)
def repose_at_rest(size: str) -> list[CheckRow]:
    """Cones built at 45 degrees (full: also dry sand at 40 and 50) slump to the preset's angle at rest."""
    from wam.datagen.mpm.calibrate import REST_SPEED_M_S, measure_repose_angle
    from wam.datagen.mpm.materials import MPM_PRESETS

    cases = [("dry_sand", 45.0)]
    if size == "full":
        cases = [(name, 45.0) for name in MPM_PRESETS] + [("dry_sand", 40.0), ("dry_sand", 50.0)]
    rows = []
    for name, flank in cases:
        mat = MPM_PRESETS[name]
        m = measure_repose_angle(mat, flank_deg=flank)
        rest = f"at rest after {m.settle_time_s:.1f} s" if m.at_rest else \
            f"not at rest after {m.settle_time_s:.0f} s ({m.max_speed_m_s:.3f} m/s)"
        ok = m.at_rest and abs(m.angle_deg - mat.repose_angle_deg) <= REPOSE_TOLERANCE_DEG
        rows.append(CheckRow(
            "repose angle at rest (cone slump)", DOMAIN,
            f"{name}, built at {flank:.0f} deg, 3 m, spacing 0.2 m, CPU",
            f"{m.angle_deg:.1f} deg, {rest}",
            f"{mat.repose_angle_deg:.0f} deg +- {REPOSE_TOLERANCE_DEG:.0f}, "
            f"every particle < {REST_SPEED_M_S} m/s",
            bool(ok), m.angle_deg,
        ))
    return rows


@register(DOMAIN)
def scoop_bookkeeping(size: str) -> list[CheckRow]:
    """Particle and mass conservation of one scoop, and the map's closure against the loaded volume."""
    spacing = 0.2 if size == "full" else 0.25
    scene, (oc, air), count0, (pre_pts, pre_active) = bench_scoop(spacing)
    case = f"bench cut, spacing {spacing} m, CPU"
    lost = (count0 - oc.removed_particles) - oc.active_after
    rows = [
        CheckRow(
            "particle conservation",
            DOMAIN,
            case,
            f"{lost} unaccounted of {count0}",
            "0",
            lost == 0 and oc.active_before == count0,
            float(lost),
        )
    ]
    m = scene.material.bulk_density_kg_m3 * spacing**3
    mass = abs(oc.mass_after_kg - (oc.mass_before_kg - oc.removed_particles * m)) / oc.mass_before_kg
    rows.append(
        CheckRow(
            "mass conservation per scoop", DOMAIN, case, f"{mass:.1e} rel", "<= 1e-5 rel", mass <= 1e-5, mass
        )
    )
    speed = scene.max_speed_m_s()
    drop, settle = _drop_m3(oc), _drop_m3(air)
    loaded = oc.loaded_volume_m3
    closure = drop / loaded if loaded > 0 else float("nan")
    # The top surface a scanner would see, for comparison: the bucket leaves it loose and rough.
    top_drop = _top_surface_m3(pre_pts[pre_active], spacing, oc.pre) - _top_surface_m3(
        scene.positions(0), spacing, oc.post)
    rows.append(
        CheckRow(
            "label closure: map drop / loaded volume",
            DOMAIN,
            f"{case}, bank-volume map (the samples'), 0.2 m cells",
            f"{closure:.3f} (drop {drop:.2f}, loaded {loaded:.2f} m^3; top surface {top_drop / loaded:.2f}; "
            f"fastest particle {speed:.2f} m/s)",
            "1 +- 0.05",
            bool(abs(closure - 1.0) <= 0.05),
            closure,
        )
    )
    # The samples: the adapter resamples the maps onto the sample's grid (Global-60: the workspace;
    # ROI-10: a window ahead of the entry point).
    from wam.adapters.mpm import outcome_sample
    from wam.geometry.roi import roi_spec

    for roi in ("global60", "roi10"):
        sample = outcome_sample(oc, action=None, episode=0, step=0, spec=roi)
        sample_drop = -float(np.nansum(sample["delta_h"])) * roi_spec(roi).resolution_m ** 2
        ratio = sample_drop / loaded if loaded > 0 else float("nan")
        rows.append(
            CheckRow(
                "label closure: sample delta_h / loaded volume",
                DOMAIN,
                f"{case}, {roi} sample",
                f"{ratio:.3f} (drop {sample_drop:.2f} m^3)",
                "1 +- 0.05",
                bool(abs(ratio - 1.0) <= 0.05),
                ratio,
            )
        )
    net = (drop - settle) / loaded if loaded > 0 else float("nan")
    rows.append(
        CheckRow(
            "label closure net of settling (same pile, path 3 m up)",
            DOMAIN,
            f"{case}, bank-volume map, 0.2 m cells",
            f"{net:.3f} (settling alone drops {settle:.2f} m^3)",
            "1 +- 0.05",
            bool(abs(net - 1.0) <= 0.05),
            net,
        )
    )
    return rows
