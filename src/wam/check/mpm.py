"""Newton MPM's physical checks that run on the CPU: particle and mass bookkeeping of a scoop, and
label closure (the post-scoop map's volume drop against the loaded volume); see :mod:`wam.check.physics`.

The scene is a bench of dry sand with a 34-degree face and one 3 m, 0.48 m deep cut into it, at a
particle spacing of 0.25 m (small) or 0.2 m (full), simulated with Newton's implicit MPM on Warp's
CPU device. These rows measure; the repose calibration runs on the GPU (``wam generate mpm``).
"""

from __future__ import annotations

import math

import numpy as np

from wam.check.physics import CheckRow, register

__all__ = ["bench_scoop"]

DOMAIN = "mpm"


def bench_scoop(spacing_m: float, *, settle_s: float = 0.5, seed: int = 3):
    """(scene, [cut outcome, air outcome], active particles before) of one cut into a 6 m x 5 m bench
    (1 m high), beside the same pile with the same path 3 m higher (the settling alone)."""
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

    res = 0.25
    xs = (np.arange(24) + 0.5) * res
    z = np.clip(math.tan(math.radians(34.0)) * (4.0 - xs), 0.0, 1.0)[:, None] * np.ones((1, 20))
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
    )
    scene.settle(max_time_s=settle_s, min_time_s=settle_s)
    count0 = int(scene.active_mask(0).sum())
    outcomes = run_scoops(scene, [cut, air], [terrain, terrain], settle_s=settle_s)
    return scene, outcomes, count0


def _drop_m3(oc) -> float:
    return float(np.nansum(oc.pre.z) - np.nansum(oc.post.z)) * oc.pre.cell_area_m2


@register(DOMAIN)
def scoop_bookkeeping(size: str) -> list[CheckRow]:
    """Particle and mass conservation of one scoop, and the map's closure against the loaded volume."""
    spacing = 0.2 if size == "full" else 0.25
    scene, (oc, air), count0 = bench_scoop(spacing)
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
    drop, settle = _drop_m3(oc), _drop_m3(air)
    loaded = oc.loaded_volume_m3
    closure = drop / loaded if loaded > 0 else float("nan")
    rows.append(
        CheckRow(
            "label closure: map drop / loaded volume",
            DOMAIN,
            f"{case}, 0.25 m map",
            f"{closure:.3f} (drop {drop:.2f}, loaded {loaded:.2f} m^3)",
            "1 +- 0.05",
            bool(abs(closure - 1.0) <= 0.05),
            closure,
        )
    )
    net = (drop - settle) / loaded if loaded > 0 else float("nan")
    rows.append(
        CheckRow(
            "label closure net of settling (same pile, path 3 m up)",
            DOMAIN,
            f"{case}, 0.25 m map",
            f"{net:.3f} (settling alone drops {settle:.2f} m^3)",
            "1 +- 0.05",
            bool(abs(net - 1.0) <= 0.05),
            net,
        )
    )
    return rows
