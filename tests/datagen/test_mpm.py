"""Newton implicit-MPM domain: scene, materials, scoops, store (real Newton/Warp on the CPU)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wam.datagen.minslope.materials import MATERIALS
from wam.datagen.mpm.materials import (
    FINE_REST_FLOOR_TOLERANCE_DEG,
    MPM_PRESETS,
    REPOSE_CALIBRATION,
    REPOSE_CALIBRATION_BY_COHESION,
    REPOSE_CALIBRATION_BY_SPACING,
    REST_FLOOR_TOLERANCE_DEG,
    friction_for_repose,
    mpm_material,
    repose_calibration,
    repose_for_friction,
)
from wam.datagen.mpm.scene import particles_from_heights
from wam.errors import InputError
from wam.geometry.grid import HeightGrid

newton = pytest.importorskip("newton")

SPACING = 0.25


def _face(nx=24, ny=20, res=0.25, height=1.0, face_x=4.0):
    """A bench of material with a 34-degree face towards +x (the loader's side)."""
    xs = (np.arange(nx) + 0.5) * res
    z = np.clip(math.tan(math.radians(34.0)) * (face_x - xs), 0.0, height)[:, None] * np.ones((1, ny))
    return HeightGrid(z, 0.0, 0.0, res)


def test_particles_fill_the_terrain_volume():
    terrain = _face()
    pts = particles_from_heights(terrain, spacing_m=0.125)
    volume = float(terrain.z.sum()) * terrain.cell_area_m2
    assert abs(len(pts) * 0.125**3 - volume) / volume < 0.05
    # Every particle lies under the terrain of its cell and above the ground.
    i, j = terrain.index_of(pts[:, 0], pts[:, 1])
    assert np.all(pts[:, 2] < terrain.z[i, j]) and np.all(pts[:, 2] > 0)


def test_material_map_and_calibration_table():
    for table in REPOSE_CALIBRATION_BY_COHESION.values():
        mu, angles = np.array(table).T
        assert np.all(np.diff(mu) > 0) and np.all(np.diff(angles) > 0)
    assert REPOSE_CALIBRATION_BY_COHESION[0.0] is REPOSE_CALIBRATION
    # Every preset uses the table of its own cohesion: the table maps its friction back to its angle,
    # or, below the lowest angle at which a cohesionless pile comes to rest, to that angle (at most
    # REST_FLOOR_TOLERANCE_DEG steeper than the material's).
    for name, mat in MPM_PRESETS.items():
        assert mat.cohesion_pa == MATERIALS[name].cohesion_pa
        assert mat.cohesion_pa in REPOSE_CALIBRATION_BY_COHESION
        back = repose_for_friction(mat.friction, cohesion_pa=mat.cohesion_pa)
        floor = REPOSE_CALIBRATION_BY_COHESION[mat.cohesion_pa][0][1]
        if mat.repose_angle_deg >= floor:
            assert back == pytest.approx(mat.repose_angle_deg, abs=1e-6)
        else:
            assert back == floor and mat.repose_angle_deg >= floor - REST_FLOOR_TOLERANCE_DEG
    with pytest.raises(InputError, match="calibrated range"):
        friction_for_repose(REPOSE_CALIBRATION[0][1] - REST_FLOOR_TOLERANCE_DEG - 0.5)
    # Cohesion holds a pile steeper: the same angle needs less friction the more cohesive the material.
    assert friction_for_repose(38.0, cohesion_pa=3000.0) < friction_for_repose(38.0, cohesion_pa=500.0) \
        < friction_for_repose(38.0)
    # Between calibrated cohesions the frictions are interpolated; beyond them it is an error.
    mid = friction_for_repose(38.0, cohesion_pa=1750.0)
    assert mid == pytest.approx(0.5 * (friction_for_repose(38.0, cohesion_pa=500.0)
                                       + friction_for_repose(38.0, cohesion_pa=3000.0)))
    with pytest.raises(InputError, match="calibrated cohesions"):
        friction_for_repose(38.0, cohesion_pa=1.0e4)
    # Newton's friction is not tan(phi): the calibrated value for 40 degrees differs from tan(40).
    assert abs(friction_for_repose(40.0) - math.tan(math.radians(40.0))) > 0.05
    with pytest.raises(InputError, match="calibrated range"):
        friction_for_repose(70.0)
    sand = mpm_material(MATERIALS["dry_sand"])
    assert sand.bulk_density_kg_m3 == MATERIALS["dry_sand"].bulk_density_kg_m3
    assert sand.friction == pytest.approx(friction_for_repose(34.0))
    wet = MPM_PRESETS["moist_sand"]
    assert wet.newton_parameters()["yield_stress"] == pytest.approx(math.sqrt(2) * (3000.0 + 100.0))
    with pytest.raises(InputError, match="unknown MPM material"):
        mpm_material("butter")


def test_presets_take_the_friction_calibrated_at_their_particle_spacing():
    """At 0.1 m (the GPU store's FINE) the grid holds a pile at another angle for the same friction, so
    the presets there take the friction of the 0.1 m tables; at 0.2 m they are the presets as defined."""
    fine = REPOSE_CALIBRATION_BY_SPACING[0.1]
    for table in fine.values():
        mu, angles = np.array(table).T
        assert np.all(np.diff(mu) > 0) and np.all(np.diff(angles) > 0)
    assert repose_calibration(0.2) == REPOSE_CALIBRATION_BY_COHESION
    for name, mat in MPM_PRESETS.items():
        assert mpm_material(name, spacing_m=0.2) == mat
        at_fine = mpm_material(name, spacing_m=0.1)
        assert at_fine == mpm_material(MATERIALS[name], spacing_m=0.1)  # name or MinSlope material
        floor = fine[mat.cohesion_pa][0][1]
        back = repose_for_friction(at_fine.friction, cohesion_pa=mat.cohesion_pa, spacing_m=0.1)
        assert back == pytest.approx(max(mat.repose_angle_deg, floor), abs=1e-6)
        assert mat.repose_angle_deg >= floor - FINE_REST_FLOOR_TOLERANCE_DEG
    # Every material is calibrated at 0.1 m; all but dry sand (on the step at both spacings) move.
    assert set(fine) == set(REPOSE_CALIBRATION_BY_COHESION)
    assert {n for n in MPM_PRESETS if mpm_material(n, spacing_m=0.1).friction != MPM_PRESETS[n].friction} \
        == set(MPM_PRESETS) - {"dry_sand"}
    # An MpmMaterial keeps its (explicit) friction unless an angle is asked for.
    sand = MPM_PRESETS["dry_sand"]
    assert mpm_material(sand, spacing_m=0.1) is sand
    assert mpm_material(sand, spacing_m=0.1, repose_angle_deg=34.0) == mpm_material("dry_sand", spacing_m=0.1)
    # A spacing without tables uses the 0.2 m ones; the messages name the table used.
    assert friction_for_repose(37.0, spacing_m=0.15) == friction_for_repose(37.0)
    with pytest.raises(InputError, match=r"REPOSE_CALIBRATION_BY_SPACING\[0.1\]\[0\]"):
        friction_for_repose(70.0, spacing_m=0.1)


@pytest.fixture(scope="module")
def scooped():
    """Two piles in one model: env 0 cuts into the face, env 1 runs the same path 3 m higher (air)."""
    from wam.datagen.mpm.scene import MpmScene
    from wam.datagen.mpm.scoop import run_scoops
    from wam.datagen.mpm.settings import COARSE
    from wam.datagen.particle_piles import trim_approach
    from wam.geometry.bucket import Bucket
    from wam.geometry.scoop_path import scoop_path
    from wam.geometry.trajectory import BucketTrajectory

    terrain = _face()
    a = np.zeros(7)
    a[3], a[4] = -0.5, 0.6  # 3 m cut, 0.48 m deep
    path = scoop_path(terrain, a, anchor_xy=np.array([4.0, 2.5]))
    cut = trim_approach(path.trajectory)
    air = BucketTrajectory(cut.t_s, cut.lip_xyz + np.array([0.0, 0.0, 3.0]), cut.heading_rad, cut.pitch_rad,
                           cut.roll_rad, cut.phase)
    settings = COARSE.with_(spacing_m=SPACING)
    scene = MpmScene([terrain, terrain], material=MPM_PRESETS["dry_sand"], settings=settings, bucket=Bucket(),
                     seed=3, walls=True)
    scene.settle(max_time_s=0.5, min_time_s=0.5)
    count0 = [int(scene.active_mask(e).sum()) for e in range(2)]
    out = run_scoops(scene, [cut, air], [terrain, terrain], settle_s=0.5)
    return scene, out, count0


def test_scoop_conserves_particles_and_mass_except_the_load(scooped):
    scene, out, count0 = scooped
    s = scene.settings.spacing_m
    m = MPM_PRESETS["dry_sand"].bulk_density_kg_m3 * s**3
    for e, oc in enumerate(out):
        assert oc.active_before == count0[e]
        assert oc.active_after == oc.active_before - oc.removed_particles
        assert oc.mass_after_kg == pytest.approx(oc.mass_before_kg - oc.removed_particles * m, rel=1e-5)
        # The removed load is the loaded volume: count x s^3 (bulk volume through the packing fraction).
        assert oc.loaded_volume_m3 == pytest.approx(oc.removed_particles * s**3, rel=1e-6)
        assert np.all(np.isfinite(scene.positions(e)))


def test_loaded_volume_positive_for_a_cut_and_zero_through_air(scooped):
    _, (cut, air), _ = scooped
    assert cut.loaded_volume_m3 > 0.3
    assert cut.loaded_volume_m3 < 1.5 * 6.0
    assert air.loaded_volume_m3 == 0.0 and air.removed_particles == 0
    # The cut lowers the surface by more than the air pass, in which only settling changes it.
    drop_cut = (np.nansum(cut.pre.z) - np.nansum(cut.post.z)) * cut.pre.cell_area_m2
    drop_air = (np.nansum(air.pre.z) - np.nansum(air.post.z)) * air.pre.cell_area_m2
    print(f"loaded {cut.loaded_volume_m3:.2f} m^3, drop {drop_cut:.2f} (cut) {drop_air:.2f} (air) m^3")
    assert drop_cut > drop_air + 0.5 * cut.loaded_volume_m3
    # The maps hold the particles' bank volume, the load's measure: with the bench walled where it
    # meets the map's edge, the drop closes on the load, and the air pass leaves the volume alone.
    assert drop_cut == pytest.approx(cut.loaded_volume_m3, rel=0.05)
    assert abs(drop_air) < 0.01 * cut.loaded_volume_m3


def test_fixed_seed_reproduces_on_cpu():
    from wam.datagen.mpm.scene import MpmScene
    from wam.datagen.mpm.settings import COARSE

    def run(seed):
        scene = MpmScene([_face(nx=12, ny=10)], material=MPM_PRESETS["gravel"],
                         settings=COARSE.with_(spacing_m=SPACING), seed=seed)
        scene.step(10)
        return scene.positions(0)

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_a_pile_far_from_the_origin_rests_on_the_ground():
    """A pile 600 m out settles like the one at the origin (Newton's MPM makes an "infinite" plane a
    1000 m mesh: piles past 500 m fell through it, and GPU runs of 36 piles loaded nothing past the 17th)."""
    from wam.datagen.mpm.scene import MpmScene
    from wam.datagen.mpm.settings import COARSE

    scene = MpmScene([_face(nx=12, ny=10)] * 2, material=MPM_PRESETS["gravel"],
                     settings=COARSE.with_(spacing_m=SPACING), seed=2, env_stride_m=600.0)
    assert scene.envs[1].offset[0] >= 600.0
    scene.step(15)
    near, far = scene.positions(0), scene.positions(1)
    assert far[:, 2].min() > -SPACING
    np.testing.assert_allclose(far[:, 2].mean(), near[:, 2].mean(), atol=0.02)


def test_checkpoint_round_trip(tmp_path):
    from wam.datagen.mpm.scene import MpmScene
    from wam.datagen.mpm.settings import COARSE

    settings = COARSE.with_(spacing_m=SPACING)
    scene = MpmScene([_face(nx=12, ny=10)], material=MPM_PRESETS["dry_sand"], settings=settings, seed=1)
    scene.step(5)
    scene.remove(0, np.arange(10))
    scene.save_checkpoint(tmp_path / "c.npz")
    other = MpmScene([_face(nx=12, ny=10)], material=MPM_PRESETS["dry_sand"], settings=settings, seed=1)
    other.load_checkpoint(tmp_path / "c.npz")
    np.testing.assert_array_equal(other.positions(0), scene.positions(0))
    assert other.active_mask(0).sum() == scene.active_mask(0).sum() == scene.envs[0].count - 10
    (tmp_path / "bad.npz").write_bytes(b"not a checkpoint")
    from wam.errors import StoreError

    with pytest.raises(StoreError, match=r"bad\.npz"):
        other.load_checkpoint(tmp_path / "bad.npz")


# Dry sand's friction (0.695) sits on the step between creeping and locking (docs/mpm.md): the
# calibration's seed locks at 36.7 deg, seeds 11 and 12 still creep at 8 s (34.1 and 34.8 deg).
_CREEP_EDGE = pytest.mark.xfail(reason="dry sand's friction is at the creep/lock step: other seeds are "
                                "not at rest after 8 s (docs/mpm.md)", strict=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(n, marks=_CREEP_EDGE) if n == "dry_sand" else n
                                  for n in MATERIALS])
def test_settled_pile_slope_within_3_degrees_of_its_material(name):
    """Each preset as used (friction, cohesion + numerical cohesion, COARSE) built at 45 degrees slumps
    to rest within 3 degrees of its material's MinSlope repose angle. The cones are jittered with
    other seeds than the calibration's (seed 0), so this checks the preset on piles it was not fitted
    on, not the interpolation."""
    from wam.datagen.mpm.calibrate import measure_repose_angle

    mat = MPM_PRESETS[name]
    target = math.degrees(MATERIALS[name].repose_angle_rad)
    for seed in (11, 12):
        m = measure_repose_angle(mat, seed=seed)
        print(f"{name} seed {seed}: friction {mat.friction:.3f}, cohesion {mat.cohesion_pa:.0f} Pa -> "
              f"{m.angle_deg:.1f} deg (material {target:.0f}), at rest {m.at_rest} "
              f"after {m.settle_time_s:.1f} s")
        assert m.at_rest, m  # every particle slower than 0.03 m/s, not a snapshot of a moving pile
        assert abs(m.angle_deg - target) <= 3.0, m


# At 0.1 m no friction holds a cohesionless cone at rest below 38.9 deg: dry sand stands 4.9 deg steep.
_NO_FINE_DRY_SAND = pytest.mark.xfail(reason="no friction holds dry sand at rest within 3 degrees at 0.1 m "
                                      "(docs/mpm.md)", strict=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(n, marks=_NO_FINE_DRY_SAND) if n == "dry_sand" else n
                                  for n in MATERIALS])
def test_fine_settled_pile_slope_within_3_degrees_of_its_material(name):
    """At 0.1 m particles (FINE, the GPU store) each preset as the generator uses it there (the 0.1 m
    friction) comes to rest within 3 degrees of its material's angle, on a cone of a seed the 0.1 m
    tables were not measured on."""
    from wam.datagen.mpm.calibrate import measure_repose_angle
    from wam.datagen.mpm.settings import FINE

    mat = mpm_material(name, spacing_m=FINE.spacing_m)
    m = measure_repose_angle(mat, settings=FINE, seed=12)
    print(f"{name} at 0.1 m, seed 12: friction {mat.friction:.4f} -> {m.angle_deg:.1f} deg "
          f"(material {mat.repose_angle_deg:.0f}), at rest {m.at_rest} after {m.settle_time_s:.1f} s")
    assert m.at_rest, m
    assert abs(m.angle_deg - mat.repose_angle_deg) <= 3.0, m


@pytest.mark.slow
def test_full_face_cut_loads_a_plausible_fraction_of_capacity(bench_face):
    """The longest, deepest cut into a 3 m face sweeps more than the rated capacity: along the MPM
    domain's path (level crowd, curl once full) the bucket must come out with a stockpile loader's
    fill factor (physics.md: 1.0-1.1 easy loading of sand; 0.8 is a poor one), and the
    surface-following shared path fills less (measured 0.70 vs 1.00, docs/mpm.md)."""
    from wam.datagen.mpm.scene import MpmScene
    from wam.datagen.mpm.scoop import run_scoops
    from wam.datagen.mpm.settings import COARSE
    from wam.datagen.particle_paths import LEVEL_CROWD_STYLE, SURFACE_STYLE, particle_scoop_path
    from wam.datagen.particle_piles import trim_approach
    from wam.geometry.bucket import Bucket
    from wam.geometry.edge_strip import swept_volumes
    from wam.geometry.scoop_path import scoop_profiles

    terrain, anchor = bench_face
    a = np.zeros(7)
    a[3], a[4] = 1.0, 1.0  # 4.5 m cut, 0.55 m deep
    bucket = Bucket()
    swept = float(swept_volumes(terrain, scoop_profiles(terrain, a[None], anchor), bucket=bucket)[0])
    assert swept > bucket.heaped_capacity_m3  # a full face: the cut alone could fill the bucket
    paths = [particle_scoop_path(terrain, a, anchor_xy=anchor, bucket=bucket, style=st)
             for st in (LEVEL_CROWD_STYLE, SURFACE_STYLE)]
    scene = MpmScene([terrain, terrain], material=MPM_PRESETS["dry_sand"], settings=COARSE, bucket=bucket,
                     seed=3, walls=True)
    scene.settle(max_time_s=0.5, min_time_s=0.5)
    crowd, follow = run_scoops(scene, [trim_approach(p.trajectory) for p in paths], [terrain, terrain],
                               settle_s=0.3)
    fill = crowd.loaded_volume_m3 / bucket.heaped_capacity_m3
    print(f"swept {swept:.2f} m^3; loaded {crowd.loaded_volume_m3:.2f} m^3 (fill {fill:.2f}) crowding, "
          f"{follow.loaded_volume_m3:.2f} m^3 following the surface")
    assert 0.80 <= fill <= 1.2
    assert crowd.loaded_volume_m3 > follow.loaded_volume_m3
    m = MPM_PRESETS["dry_sand"].bulk_density_kg_m3 * COARSE.spacing_m**3
    for oc in (crowd, follow):
        assert oc.active_after == oc.active_before - oc.removed_particles
        assert oc.mass_after_kg == pytest.approx(oc.mass_before_kg - oc.removed_particles * m, rel=1e-5)


def test_slump_study_options_reach_newton():
    """The calibration's ``--set`` options land in Newton's config and per-particle attributes."""
    from dataclasses import replace

    from wam.datagen.mpm.calibrate import _main, _options
    from wam.datagen.mpm.scene import MpmScene
    from wam.datagen.mpm.settings import COARSE

    material, settings = _options(["hardening=5", "viscosity_pa_s=1e4", "integration_scheme=gimp",
                                   "critical_fraction=0.5", "max_iterations=30"])
    assert material == {"hardening": 5.0, "viscosity_pa_s": 1.0e4}
    assert settings == {"integration_scheme": "gimp", "critical_fraction": 0.5, "max_iterations": 30}
    cfg = COARSE.with_(spacing_m=SPACING, **settings).newton_config()
    assert (cfg.integration_scheme, cfg.critical_fraction, cfg.max_iterations) == ("gimp", 0.5, 30)
    scene = MpmScene([_face(nx=8, ny=6)], material=replace(MPM_PRESETS["dry_sand"], **material),
                     settings=COARSE.with_(spacing_m=SPACING), seed=0)
    np.testing.assert_array_equal(np.unique(scene.model.mpm.hardening.numpy()), [5.0])
    np.testing.assert_array_equal(np.unique(scene.model.mpm.viscosity.numpy()), [1.0e4])
    for bad, why in (["foo=1"], "expected NAME=VALUE"), (["max_iterations=2.5"], "not an integer"):
        with pytest.raises(InputError, match=why):
            _options(bad)
        with pytest.raises(SystemExit) as stop:
            _main(["--set", bad[0]])
        assert stop.value.code == 2
