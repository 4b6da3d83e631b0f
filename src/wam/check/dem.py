"""The Warp DEM's physical checks on Warp's CPU device: the repose angle of poured heaps at rest, the
packing fraction of a settled bed, and the sphere and label bookkeeping of scoops on a pile section;
see :mod:`wam.check.physics`.

Repose: heaps poured in batches of nine spheres and settled until every sphere is slower than
0.02 m/s (:func:`wam.datagen.dem.calibrate.measure`), as many heaps of the same seeds as the
calibration averages (:data:`wam.datagen.dem.calibrate.CALIBRATION_HEAPS`); the mean passes within 2
degrees of the preset's nominal angle, every heap at rest. Packing: a 3 m x 3 m box filled 2 m high
between walls and settled; the solid fraction sampled away from its boundaries
(:func:`wam.datagen.dem.calibrate.bulk_packing`) against the bulk range 0.55-0.64. Scoops: one pile
section of the generator's first episode with the generator's action choice; every sphere is either
still in the pile or in the load, and the section's bank-volume map (the samples') drops by the
loaded volume (particle volume over the packing fraction) in every scoop, as do the samples on
Global-60; the top surface's drop and map fraction are listed beside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wam.check.physics import CheckRow, register
from wam.geometry.grid import GridSpec, HeightGrid

__all__ = ["SectionScoops", "section_scoops"]

DOMAIN = "dem"
REPOSE_TOLERANCE_DEG = 2.0
PACKING_RANGE = (0.55, 0.64)  # random packings of near-monosized spheres, loose to dense
CLOSURE_TOLERANCE = 0.05


@dataclass
class SectionScoops:
    """Scoops on one pile section and what the maps saw.

    Attributes:
        spec: The episode the section comes from.
        outcomes: One per scoop (their ``pre``/``post`` are the samples' bank-volume maps).
        paths: The chosen scoop paths (the samples' trajectories).
        tops: The top-surface map (``z + r``, what a scanner sees) before the first scoop and after
            each one, ``scoops + 1`` maps.
        section_solid_m3: Solid volume of the spheres whose centre lies on the section's map, at the
            same times [m^3].
        packing_fraction: The preset's packing fraction, the label's and the bank-volume map's.
    """

    spec: object
    outcomes: list
    paths: list
    tops: list
    section_solid_m3: list
    packing_fraction: float


def section_scoops(*, radius_m: float, section_m: float, scoops: int, settle_s: float = 3.0,
                   seed: int = 0) -> SectionScoops:
    """``scoops`` scoops on the pile section of the generator's first episode."""
    from wam.datagen.dem.materials import dem_material
    from wam.datagen.dem.scene import DemScene
    from wam.datagen.dem.scoop import particle_surface, run_scoops, surface
    from wam.datagen.particle_piles import choose_action, episode_specs, pile_section, trim_approach
    from wam.geometry.bucket import DEFAULT_BUCKET

    (spec,) = episode_specs(1, seed=seed)
    grid, anchor = pile_section(spec, section_m=section_m, bucket=DEFAULT_BUCKET)
    material = dem_material(spec.material)
    scene = DemScene([grid], material=[material], radius_m=radius_m, bucket=DEFAULT_BUCKET, device="cpu",
                     seed=seed)
    scene.settle(max_time_s=settle_s)
    rng = np.random.default_rng([seed, spec.episode])
    g = GridSpec.of(grid)

    def scanned() -> tuple[HeightGrid, float]:
        pts, r = scene.positions(0), scene.radii(0)
        on = ((pts[:, 0] >= g.x0_m) & (pts[:, 0] < g.x0_m + g.nx * g.resolution_m)
              & (pts[:, 1] >= g.y0_m) & (pts[:, 1] < g.y0_m + g.ny * g.resolution_m))
        return particle_surface(pts, r, g), float((4.0 / 3.0 * np.pi * r[on] ** 3).sum())

    top, solid = scanned()
    run = SectionScoops(spec, [], [], [top], [solid], material.packing_fraction)
    for _ in range(scoops):
        _, path = choose_action(surface(scene, 0, grid), anchor, rng, bucket=DEFAULT_BUCKET)
        (oc,) = run_scoops(scene, [trim_approach(path.trajectory)], [grid], settle_s=settle_s)
        run.outcomes.append(oc)
        run.paths.append(path)
        top, solid = scanned()
        run.tops.append(top)
        run.section_solid_m3.append(solid)
        if path.face_found:
            anchor = path.b_xy.copy()
    return run


def _volume_m3(grid: HeightGrid) -> float:
    return float(np.nansum(np.nan_to_num(grid.z))) * grid.resolution_m**2


@register(DOMAIN)
def repose_at_rest(size: str) -> list[CheckRow]:
    """Poured heaps of each preset (small: dry sand, one heap) stand at its nominal angle at rest."""
    from wam.datagen.dem import calibrate
    from wam.datagen.dem.materials import DEM_PRESETS

    radius, spheres = calibrate.CALIBRATION_RADIUS_M, calibrate.CALIBRATION_SPHERES
    # The calibration's heaps: a single heap scatters by 1-4 degrees (moist sand's cohesive clumps
    # most), so fewer heaps test the scatter, not the calibration.
    heaps_of = calibrate.CALIBRATION_HEAPS
    cases = {"dry_sand": 1} if size == "small" else {name: heaps_of[name] for name in DEM_PRESETS}
    rows = []
    for name, heaps in cases.items():
        mat = DEM_PRESETS[name]
        runs = [calibrate.measure(mat, radius_m=radius, spheres=spheres, seed=k) for k in range(heaps)]
        angles = np.array([r["repose_deg"] for r in runs])
        angle = float(angles.mean())
        spread = f", standard error {angles.std(ddof=1) / np.sqrt(heaps):.1f}" if heaps > 1 else ""
        at_rest = all(r["at_rest"] for r in runs)
        rest = "at rest" if at_rest else f"not at rest ({max(r['max_speed_m_s'] for r in runs):.3f} m/s)"
        ok = at_rest and abs(angle - mat.nominal_repose_deg) <= REPOSE_TOLERANCE_DEG
        rows.append(CheckRow(
            "repose angle at rest (poured heap)", DOMAIN,
            f"{name}, {heaps} heap(s) of {spheres} spheres, radius {radius} m, CPU",
            f"{angle:.1f} deg{spread}, {rest}",
            f"{mat.nominal_repose_deg:.0f} deg +- {REPOSE_TOLERANCE_DEG:.0f}, every sphere < 0.02 m/s",
            bool(ok), angle,
        ))
    return rows


@register(DOMAIN)
def bed_packing(size: str) -> list[CheckRow]:
    """The settled bed's solid fraction lies in the bulk range of sphere packings."""
    from wam.datagen.dem.calibrate import bulk_packing
    from wam.datagen.dem.materials import DEM_PRESETS

    radius = 0.15  # a box of about 900 spheres; coarser, too few lie away from the walls
    names = ["dry_sand"] if size == "small" else list(DEM_PRESETS)
    rows = []
    lo, hi = PACKING_RANGE
    for name in names:
        phi = bulk_packing(DEM_PRESETS[name], radius_m=radius)["interior"]
        rows.append(CheckRow(
            "packing fraction of a settled bed", DOMAIN, f"{name}, 3 x 3 x 2 m box, radius {radius} m, CPU",
            f"{phi:.3f}", f"{lo}-{hi}", bool(lo <= phi <= hi), phi,
        ))
    return rows


@register(DOMAIN)
def scoop_bookkeeping(size: str) -> list[CheckRow]:
    """Sphere conservation of every scoop; the map's closure on the loaded volume, in the section's
    map and in the samples; the top surface's drop and map fraction beside it."""
    from wam.adapters.core import make_sample
    from wam.geometry.bucket import DEFAULT_BUCKET
    from wam.geometry.roi import roi_frame_for, roi_spec

    radius, section = (0.2, 8.0) if size == "small" else (0.15, 10.0)
    scoops = 3 if size == "small" else 5
    run = section_scoops(radius_m=radius, section_m=section, scoops=scoops)
    outcomes = run.outcomes
    case = f"{run.spec.material.name} section {section:.0f} m, radius {radius} m, {scoops} scoops, CPU"
    lost = sum(abs(oc.active_before - oc.removed_particles - oc.active_after) for oc in outcomes)
    rows = [CheckRow("sphere conservation per scoop", DOMAIN, case, f"{lost} unaccounted", "0", lost == 0,
                     float(lost))]
    phi = run.packing_fraction
    loaded = np.array([oc.loaded_volume_m3 for oc in outcomes])
    drop = np.array([_volume_m3(oc.pre) - _volume_m3(oc.post) for oc in outcomes])
    solid = np.array(run.section_solid_m3)
    # Spheres that left the section's map (past its open face side) at the label's packing.
    left = (solid[:-1] - solid[1:]) / phi - loaded
    each = drop / np.where(loaded > 0, loaded, np.nan)
    ratio = drop.sum() / loaded.sum() if loaded.sum() > 0 else float("nan")
    # The scanner's top surface, for comparison (not the samples' map): its drop is the load plus
    # what left, plus the change of its excess over the bank volume, i.e. of the map fraction (the
    # solid volume over the volume under the top surface) as the bucket loosens the bed.
    top = np.array([_volume_m3(t) for t in run.tops])
    top_each = (top[:-1] - top[1:]) / np.where(loaded > 0, loaded, np.nan)
    fractions = solid / top
    left_m3 = round(float(left.sum()), 2) + 0.0  # no "-0.00" from rounding
    per_top = ", ".join(f"{v:.2f}" for v in top_each)
    rows.append(CheckRow(
        "label closure: map drop / loaded volume", DOMAIN,
        f"{case}, bank-volume map (the samples'), 0.2 m cells, every scoop",
        f"{ratio:.3f} (drop {drop.sum():.2f}, loaded {loaded.sum():.2f} m^3; per scoop "
        f"{np.nanmin(each):.3f}-{np.nanmax(each):.3f}; left the section {left_m3:.2f} m^3; "
        f"top surface {(top[0] - top[-1]) / loaded.sum():.3f}, per scoop {per_top}, "
        f"its map fraction {' -> '.join(f'{v:.3f}' for v in fractions)})",
        f"1 +- {CLOSURE_TOLERANCE}, every scoop",
        bool(np.all(np.abs(each - 1.0) <= CLOSURE_TOLERANCE)), ratio,
    ))
    # The samples: the maps resampled onto each sample's grid (Global-60: the workspace; ROI-10: a
    # window from 1 m behind the path's first frame, which need not hold the whole drop: the share
    # of the section map's drop outside it is listed).
    for roi in ("global60", "roi10"):
        spec = roi_spec(roi)
        sample_drop, outside = 0.0, 0.0
        for k, (oc, path) in enumerate(zip(outcomes, run.paths, strict=True)):
            sample = make_sample(oc.pre, oc.post, path.trajectory, bucket=DEFAULT_BUCKET, spec=spec,
                                 volume_m3=oc.loaded_volume_m3, episode=0, step=k)
            sample_drop -= float(np.nansum(sample["delta_h"])) * spec.resolution_m**2
            if not spec.world_fixed:
                xs, ys = oc.pre.cell_centers()
                centres = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
                local = roi_frame_for(path.trajectory, DEFAULT_BUCKET, spec).to_local(centres)
                window = ((local[..., 0] >= spec.x_min_m) & (local[..., 0] <= spec.x_min_m + spec.size_m)
                          & (local[..., 1] >= spec.y_min_m) & (local[..., 1] <= spec.y_min_m + spec.size_m))
                outside += float(np.nansum((oc.pre.z - oc.post.z)[~window])) * oc.pre.resolution_m**2
        sample_ratio = sample_drop / loaded.sum() if loaded.sum() > 0 else float("nan")
        beyond = "" if spec.world_fixed else f"; outside the window {outside / loaded.sum():.3f}"
        rows.append(CheckRow(
            "label closure: sample delta_h / loaded volume", DOMAIN, f"{case}, {roi} samples",
            f"{sample_ratio:.3f} (drop {sample_drop:.2f} m^3{beyond})", f"1 +- {CLOSURE_TOLERANCE}",
            bool(abs(sample_ratio - 1.0) <= CLOSURE_TOLERANCE), sample_ratio,
        ))
    return rows
