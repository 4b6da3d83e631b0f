"""MinSlope simulator physics and environment API."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from wam.datagen.minslope import MATERIALS, MinSlopeEnv, admissible_mask, geometries, test_configurations
from wam.datagen.minslope.piles import _N_BINS, FAMILIES, SPLIT_SIZES, training_configurations
from wam.datagen.minslope.relax import max_slope_excess_deg, relax_all

CELL_M2 = 0.04
MAX_ACTION = np.array([0.0, 0.0, 1.0, 1.0, 1.0, -1.0, -1.0])  # longest, deepest, least curl: spills


@pytest.fixture(scope="module")
def env():
    return MinSlopeEnv(geometries("train")[0], MATERIALS["dry_sand"], seed=3)


def _volume(grid):
    return float(grid.z.sum()) * CELL_M2


def test_piles_cover_families_volumes_and_sit_at_rest():
    for split, n in SPLIT_SIZES.items():
        geoms = geometries(split)
        assert len(geoms) == n
        assert {g.family for g in geoms} == set(FAMILIES)
    for g in geometries("train")[:6]:
        for m in (MATERIALS["dry_sand"], MATERIALS["gravel"]):
            z = g.build(m).z
            v = float(z.sum()) * CELL_M2
            assert 2000.0 * 0.98 <= v <= 4000.0 * 1.02
            assert max_slope_excess_deg(z, resolution_m=0.2, repose_angle_rad=m.repose_angle_rad) <= 0.1
            # Work face on +x: the pile's +x edge lies well inside Omega with room for the loader.
            occupied = np.flatnonzero(z.any(axis=1))
            assert occupied[-1] * 0.2 < 50.0


def test_splits_are_geometry_disjoint():
    bins = {s: {(g.family, int(g.u * _N_BINS)) for g in geometries(s)} for s in SPLIT_SIZES}
    assert not bins["train"] & bins["val"]
    assert not bins["train"] & bins["test"]
    assert not bins["val"] & bins["test"]
    first, second = test_configurations(32), test_configurations(32)
    assert len(first) == 32 and len({(p.name, m.name) for p, m, _ in first}) == 32
    assert [(p, m.name, s) for p, m, s in first] == [(p, m.name, s) for p, m, s in second]
    assert len(training_configurations()) == 24 * 4


def test_materials_have_handbook_repose_angles():
    ranges = {"dry_sand": (30, 35), "gravel": (35, 45), "iron_ore_fines": (35, 40), "moist_sand": (35, 45)}
    assert len(MATERIALS) >= 4
    for name, (lo, hi) in ranges.items():
        assert lo <= MATERIALS[name].repose_angle_deg <= hi


def test_relaxation_conserves_mass_and_reaches_repose(rng):
    z = np.zeros((80, 80))
    z[30:50, 30:50] = rng.uniform(0.0, 3.0, size=(20, 20))  # a jumble of columns, far too steep
    before = z.sum()
    relax_all(z, resolution_m=0.2, repose_angle_rad=np.radians(34.0))
    assert z.sum() == pytest.approx(before, rel=1e-12)
    assert z.min() >= 0.0
    assert max_slope_excess_deg(z, resolution_m=0.2, repose_angle_rad=np.radians(34.0)) <= 0.5


def test_scoops_conserve_mass_respect_repose_and_capacity(env, rng):
    env.reset()
    v0 = env.initial_volume_m3
    actions = [MAX_ACTION, *rng.uniform(-1, 1, size=(5, 7)), MAX_ACTION]
    spilled = 0.0
    for a in actions:
        res = env.step(a)
        # Volume in the bucket + terrain after = terrain before (cut, push, spill, relaxation).
        assert _volume(res.pre) - _volume(res.post) - res.volume_m3 == pytest.approx(0.0, abs=1e-6 * v0)
        assert res.volume_m3 <= env.material.max_fill_factor * env.bucket.heaped_capacity_m3 + 1e-12
        assert res.post.z.min() >= 0.0
        theta = env.material.repose_angle_rad
        assert max_slope_excess_deg(res.post.z, resolution_m=0.2, repose_angle_rad=theta) <= 0.5
        spilled += res.diagnostics["spilled_m3"]
    assert spilled > 0.0  # the overfilled scoops really spilled at lift
    assert env.remaining_volume_m3 == pytest.approx(_volume(env.terrain), rel=1e-9)


def test_deeper_longer_cuts_load_more_on_a_full_face(env, rng):
    env.reset()
    snap = env.snapshot()
    small, large = [], []
    for _ in range(6):
        a = rng.uniform(-1, 1, size=7)
        a[0] *= 0.3
        for lo, out in ((True, small), (False, large)):
            b = a.copy()
            b[3:5] = rng.uniform(-1.0, -0.4, size=2) if lo else rng.uniform(0.4, 1.0, size=2)
            env.restore(snap)
            out.append(env.step(b).volume_m3)
    env.restore(snap)
    assert np.mean(large) > np.mean(small) + 1.0


def test_good_scoops_fill_like_a_real_loader(env):
    env.reset()
    res = env.step(MAX_ACTION)
    # Handbook fill factors of easy loading (sand, stockpile): about 0.8-1.1 of rated capacity.
    assert 0.8 <= res.volume_m3 / env.capacity_m3 <= env.material.max_fill_factor + 1e-12
    d = res.diagnostics
    assert d["swept_volume_m3"] > env.capacity_m3
    assert d["drive_energy_J"] > 0 and 0.0 <= d["max_slip"] <= 1.0
    assert d["max_pitch_deg"] >= 0 and d["max_roll_deg"] >= 0


def test_plan_has_no_side_effects_and_matches_the_batch(env, rng):
    env.reset()
    before = env.heights.copy()
    a = rng.uniform(-1, 1, size=(5, 7))
    plans = env.plan_batch(a)
    one = env.plan(a[2])
    assert np.array_equal(env.heights, before)
    assert one.swept_volume_m3 == plans[2].swept_volume_m3
    assert np.array_equal(one.b_xy, plans[2].b_xy)
    assert one.trajectory.lip_xyz.shape == plans[2].trajectory.lip_xyz.shape
    res = env.step(a[2])
    assert res.diagnostics["swept_volume_m3"] == pytest.approx(plans[2].swept_volume_m3)
    assert res.diagnostics["cut_m3"] == pytest.approx(plans[2].swept_volume_m3)
    assert env.prev_entry_xy == pytest.approx(tuple(plans[2].e_xy))


def test_fixed_seed_reproduces_an_episode_bit_for_bit():
    pile, material, seed = test_configurations(3)[2]
    runs = []
    for _ in range(2):
        env = MinSlopeEnv(pile, material, seed=seed, max_scoops=6)
        rng = np.random.default_rng(7)
        out = []
        while not env.done:
            res = env.step(env.heuristic_action(rng))
            out.append((res.post.z.copy(), res.volume_m3, res.diagnostics["drive_energy_J"]))
        runs.append(out)
    for (za, va, ea), (zb, vb, eb) in zip(*runs, strict=True):
        assert np.array_equal(za, zb) and va == vb and ea == eb
    other = MinSlopeEnv(pile, material, seed=seed + 1)
    assert not np.array_equal(other.heights, MinSlopeEnv(pile, material, seed=seed).heights)


def test_snapshot_restore_and_pickle(env, rng):
    env.reset()
    env.step(env.heuristic_action(rng))
    snap = env.snapshot()
    a = rng.uniform(-1, 1, size=7)
    first = env.step(a)
    env.restore(snap)
    again = env.step(a)
    assert np.array_equal(first.post.z, again.post.z) and first.volume_m3 == again.volume_m3
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.heights, env.heights) and clone.scoop_index == env.scoop_index


def test_heuristic_actions_are_admissible_and_productive(env, rng):
    env.reset()
    vols = []
    for _ in range(8):
        a = env.heuristic_action(rng)
        assert admissible_mask([env.plan(a)], env)[0]
        vols.append(env.step(a).volume_m3)
    assert np.mean(vols) > 0.5 * env.capacity_m3


def test_random_action_episode_terminates(rng):
    env = MinSlopeEnv(geometries("val")[1], MATERIALS["moist_sand"], seed=5, max_scoops=25)
    while not env.done:
        env.step(rng.uniform(-1, 1, size=7))
    assert env.done and env.scoop_index == 25 and not env.success
    with pytest.raises(RuntimeError):
        env.step(np.zeros(7))


def test_low_volume_streak_relocates_the_anchor():
    env = MinSlopeEnv(geometries("train")[1], MATERIALS["gravel"], seed=2)
    away = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    env.anchor_xy = np.array([30.0, 3.0])  # off the pile: the line finds no face
    for _ in range(2):
        res = env.step(away)
        assert res.volume_m3 < 0.25
    assert env.low_volume_streak == 2
    assert 10.0 < env.anchor_xy[1] < 50.0  # moved to the thickest slice of the pile


@pytest.mark.slow
def test_heuristic_depletes_a_test_pile_well_under_1600_scoops():
    pile, material, seed = test_configurations(32)[0]
    env = MinSlopeEnv(pile, material, seed=seed)
    rng = np.random.default_rng(seed)
    while not env.done:
        env.step(env.heuristic_action(rng))
    assert env.success
    assert env.scoop_index < 1200


def test_episode_conversion_in_one_batch_equals_scoop_by_scoop(rng):
    from wam.adapters.minslope import episode_samples, record_samples, scoop_record, scoop_sample

    env = MinSlopeEnv(geometries("val")[1], MATERIALS["moist_sand"], seed=2, max_scoops=6)
    results = []
    while not env.done:
        results.append(env.step(env.heuristic_action(rng)))
    for roi in ("roi5", "roi10", "global60"):
        batch = episode_samples(results, episode=7, spec=roi)
        assert batch["height"].shape == (6, *[{"roi5": 25, "roi10": 50, "global60": 300}[roi]] * 2)
        for k, res in enumerate(results):
            one = scoop_sample(res, episode=7, step=k, spec=roi)
            for key, arr in one.items():
                np.testing.assert_array_equal(batch[key][k], arr, err_msg=f"{roi} {key}")
        assert np.array_equal(batch["step"], np.arange(6)) and (batch["episode"] == 7).all()
        assert batch["volume"] == pytest.approx([r.volume_m3 for r in results])
    # A record keeps only the ROI's window of each terrain, and converts like the full grids.
    rec = scoop_record(results[0], spec="roi10")
    assert rec.pre.z.size < 0.1 * results[0].pre.z.size
    windowed = record_samples([rec], episode=7, spec="roi10")
    from wam.adapters.core import make_sample

    full = make_sample(results[0].pre, results[0].post, results[0].plan.trajectory, spec="roi10",
                       volume_m3=results[0].volume_m3, episode=7, step=0)
    assert np.nanmax(np.abs(windowed["height"][0] - full["height"])) < 1e-5
    assert np.array_equal(windowed["sweep"][0], full["sweep"])
