"""The Warp DEM's physical checks on Warp's CPU device: the repose angle of poured heaps at rest, the
packing fraction of a settled bed, and the sphere and label bookkeeping of scoops on a pile section;
see :mod:`wam.check.physics`.

Repose: heaps poured in batches of nine spheres and settled until every sphere is slower than
0.02 m/s (:func:`wam.datagen.dem.calibrate.measure`); the mean over the heaps passes within 2 degrees
of the preset's nominal angle, every heap at rest. Packing: a 3 m x 3 m box filled 2 m high between
walls and settled; the solid fraction sampled away from its boundaries
(:func:`wam.datagen.dem.calibrate.bulk_packing`) against the bulk range 0.55-0.64. Scoops: one pile
section of the generator's first episode with the generator's action choice; every sphere is either
still in the pile or in the load, and the section's top-surface map drops by the loaded volume
(particle volume over the packing fraction) once the pile has settled from its first scoop.
"""

from __future__ import annotations

import numpy as np

from wam.check.physics import CheckRow, register

__all__ = ["section_scoops"]

DOMAIN = "dem"
REPOSE_TOLERANCE_DEG = 2.0
PACKING_RANGE = (0.55, 0.64)  # random packings of near-monosized spheres, loose to dense
CLOSURE_TOLERANCE = 0.05


def section_scoops(*, radius_m: float, section_m: float, scoops: int, settle_s: float = 3.0, seed: int = 0):
    """(scene, outcomes) of ``scoops`` scoops on the pile section of the generator's first episode."""
    from wam.datagen.dem.materials import dem_material
    from wam.datagen.dem.scene import DemScene
    from wam.datagen.dem.scoop import run_scoops, surface
    from wam.datagen.particle_piles import choose_action, episode_specs, pile_section, trim_approach
    from wam.geometry.bucket import DEFAULT_BUCKET

    (spec,) = episode_specs(1, seed=seed)
    grid, anchor = pile_section(spec, section_m=section_m, bucket=DEFAULT_BUCKET)
    scene = DemScene([grid], material=[dem_material(spec.material)], radius_m=radius_m, bucket=DEFAULT_BUCKET,
                     device="cpu", seed=seed)
    scene.settle(max_time_s=settle_s)
    rng = np.random.default_rng([seed, spec.episode])
    outcomes = []
    for _ in range(scoops):
        _, path = choose_action(surface(scene, 0, grid), anchor, rng, bucket=DEFAULT_BUCKET)
        (oc,) = run_scoops(scene, [trim_approach(path.trajectory)], [grid], settle_s=settle_s)
        outcomes.append(oc)
        if path.face_found:
            anchor = path.b_xy.copy()
    return spec, outcomes


@register(DOMAIN)
def repose_at_rest(size: str) -> list[CheckRow]:
    """Poured heaps of each preset (small: dry sand, one heap) stand at its nominal angle at rest."""
    from wam.datagen.dem.calibrate import measure
    from wam.datagen.dem.materials import DEM_PRESETS

    radius, spheres = 0.15, 600
    cases = {"dry_sand": 1} if size == "small" else dict.fromkeys(DEM_PRESETS, 3)
    rows = []
    for name, heaps in cases.items():
        mat = DEM_PRESETS[name]
        runs = [measure(mat, radius_m=radius, spheres=spheres, seed=k) for k in range(heaps)]
        angle = float(np.mean([r["repose_deg"] for r in runs]))
        at_rest = all(r["at_rest"] for r in runs)
        rest = "at rest" if at_rest else f"not at rest ({max(r['max_speed_m_s'] for r in runs):.3f} m/s)"
        ok = at_rest and abs(angle - mat.nominal_repose_deg) <= REPOSE_TOLERANCE_DEG
        rows.append(CheckRow(
            "repose angle at rest (poured heap)", DOMAIN,
            f"{name}, {heaps} heap(s) of {spheres} spheres, radius {radius} m, CPU",
            f"{angle:.1f} deg, {rest}",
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
    """Sphere conservation of every scoop; the map's closure on the loaded volume after the first."""
    radius, section = (0.2, 8.0) if size == "small" else (0.15, 10.0)
    scoops = 3 if size == "small" else 5
    spec, outcomes = section_scoops(radius_m=radius, section_m=section, scoops=scoops)
    case = f"{spec.material.name} section {section:.0f} m, radius {radius} m, {scoops} scoops, CPU"
    lost = sum(abs(oc.active_before - oc.removed_particles - oc.active_after) for oc in outcomes)
    rows = [CheckRow("sphere conservation per scoop", DOMAIN, case, f"{lost} unaccounted", "0", lost == 0,
                     float(lost))]
    # The first scoop also measures the fresh section settling around it; the later ones, the scoop.
    later = outcomes[1:]
    loaded = sum(oc.loaded_volume_m3 for oc in later)
    drop = sum(float(np.nansum(np.nan_to_num(oc.pre.z) - np.nan_to_num(oc.post.z))) * oc.pre.resolution_m**2
               for oc in later)
    ratio = drop / loaded if loaded > 0 else float("nan")
    rows.append(CheckRow(
        "label closure: map drop / loaded volume", DOMAIN, f"{case}, scoops 2-{scoops}, top-surface map",
        f"{ratio:.3f} (drop {drop:.2f}, loaded {loaded:.2f} m^3)", f"1 +- {CLOSURE_TOLERANCE}",
        bool(abs(ratio - 1.0) <= CLOSURE_TOLERANCE), ratio,
    ))
    return rows
