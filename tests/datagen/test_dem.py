"""The Warp DEM scene: a tiny pile keeps its spheres, comes to rest on the ground, between its walls."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("warp")

from wam.geometry.grid import HeightGrid


def _block(height_m: float = 1.6) -> HeightGrid:
    """A 2.4 m square block on a 3.6 m section: walls on no side (its edges are at ground level)."""
    z = np.zeros((18, 18))
    z[3:15, 3:15] = height_m
    return HeightGrid(z, 0.0, 0.0, 0.2)


def test_fcc_fill_has_the_material_packing():
    from wam.datagen.dem.scene import fcc_particles

    d = 0.25
    pts = fcc_particles(HeightGrid(np.full((20, 20), 2.0), 0.0, 0.0, 0.2), distance_m=d)
    assert pts[:, 2].max() < 2.0 and pts[:, 2].min() > 0.5 * d  # under the terrain, above the ground
    # Away from the edges an FCC lattice of spheres of diameter d fills pi / (3 sqrt 2) = 0.74 of space.
    core = np.all((pts > [1.0, 1.0, 0.5]) & (pts < [3.0, 3.0, 1.5]), axis=1)
    solid = core.sum() * np.pi / 6 * d**3 / (2.0 * 2.0 * 1.0)
    assert solid == pytest.approx(np.pi / (3 * np.sqrt(2)), rel=0.08)
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 9
    assert gaps.min() == pytest.approx(d, rel=1e-9)  # nearest neighbours exactly d apart: no overlap


def test_tiny_pile_keeps_its_spheres_and_comes_to_rest():
    from wam.datagen.dem.materials import dem_material
    from wam.datagen.dem.scene import DemScene

    scene = DemScene([_block()], material=dem_material("dry_sand"), radius_m=0.2, device="cpu", seed=1)
    n0 = scene.particle_count
    top0 = scene.positions(0)[:, 2].max()
    t = scene.settle(max_time_s=6.0, speed_m_s=0.05)
    pts = scene.positions(0)
    assert len(pts) == n0 == int(scene.active_mask(0).sum())  # nothing lost, nothing created
    assert np.all(np.isfinite(pts))
    assert pts[:, 2].min() > 0.5 * 0.2 * 0.85  # none sank through the ground plane
    assert scene.max_speeds_m_s().max() < 0.05, f"still moving after {t:.1f} s"
    assert t < 6.0
    # At rest the block has slumped (a 1.6 m vertical face does not stand) but not flattened.
    top = pts[:, 2].max()
    assert 0.5 < top < top0


def test_same_seed_same_run_and_walls_hold_a_section():
    from wam.datagen.dem.materials import dem_material
    from wam.datagen.dem.scene import DemScene

    z = np.full((12, 12), 1.2)  # material up to every edge: all four sides get walls
    grid = HeightGrid(z, 10.0, -3.0, 0.2)
    runs = []
    for _ in range(2):
        scene = DemScene([grid, grid], material=dem_material("dry_sand"), radius_m=0.2, device="cpu", seed=4)
        assert np.isfinite(scene.walls_m[:, :, 1]).all()
        scene.step(300)
        runs.append(scene.positions(1))
    assert np.array_equal(runs[0], runs[1])
    pts = runs[0]
    assert pts[:, 0].min() > 10.0 and pts[:, 0].max() < 12.4
    assert pts[:, 1].min() > -3.0 and pts[:, 1].max() < -0.6


def test_solid_fraction_of_a_touching_fcc_lattice():
    from wam.datagen.dem.calibrate import solid_fraction
    from wam.datagen.dem.scene import fcc_particles

    d = 0.25
    pts = fcc_particles(HeightGrid(np.full((20, 20), 2.0), 0.0, 0.0, 0.2), distance_m=d)
    g = np.arange(1.0, 3.0, 0.021)
    samples = np.stack(np.meshgrid(g, g, 0.5 * g, indexing="ij"), axis=-1).reshape(-1, 3)  # inside, z 0.5-1.5
    phi = solid_fraction(pts, np.full(len(pts), 0.5 * d), samples)
    assert phi == pytest.approx(np.pi / (3 * np.sqrt(2)), abs=0.01)  # 0.7405, touching spheres
    assert solid_fraction(pts, np.full(len(pts), 0.25 * d), samples) == pytest.approx(0.7405 / 8, abs=0.01)


def test_a_sphere_spinning_on_the_ground_comes_to_rest():
    """Twisting resistance: a spin about the contact normal is braked (without it, it lasts for ever)."""
    from wam.datagen.dem.materials import dem_material
    from wam.datagen.dem.scene import DemScene

    r = 0.2
    floor = HeightGrid(np.zeros((10, 10)), -1.0, -1.0, 0.2)
    scene = DemScene([floor], material=dem_material("dry_sand"), radius_m=r, device="cpu", walls=False,
                     particles=[np.array([[0.0, 0.0, 0.97 * r]])])
    scene.step(round(0.3 / scene.dt_s))  # seated on the ground
    scene.w.assign(np.array([[0.0, 0.0, 10.0]], np.float32))
    scene.step(round(1.0 / scene.dt_s))
    w = scene.w.numpy()[0]
    assert abs(w[2]) < 0.1, w  # 10 rad/s braked to rest within 1 s
    assert np.linalg.norm(scene.velocities(0)[0]) < 0.01


@pytest.mark.slow
def test_a_poured_gravel_heap_comes_to_rest_at_gravels_repose_angle():
    """One heap of the calibration (docs/dem.md): at rest, within a single heap's spread (+-3 deg) of
    the preset's 40 degrees; the settled bed's packing within random loose to random close."""
    from wam.datagen.dem.calibrate import bulk_packing, measure
    from wam.datagen.dem.materials import dem_material

    gravel = dem_material("gravel")
    row = measure(gravel, radius_m=0.15, spheres=600, max_time_s=12.0, seed=0)
    assert row["at_rest"], f"fastest sphere {row['max_speed_m_s']:.3f} m/s"
    assert abs(row["repose_deg"] - gravel.nominal_repose_deg) <= 3.0, row["repose_deg"]
    assert 0.55 <= bulk_packing(gravel, radius_m=0.15)["interior"] <= 0.64
