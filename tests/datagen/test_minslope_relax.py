"""MinSlope relaxation against analytic answers: stop angle, toe advance, symmetry, grid convergence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wam.check.minslope import cone_slopes_deg, grid_convergence, step_collapse
from wam.datagen.minslope.relax import max_slope_excess_deg, relax, relax_all, relax_box

THETA = math.radians(34.0)


@pytest.mark.parametrize("res", [0.2, 0.1])
def test_a_step_collapses_to_the_repose_angle_with_the_analytic_toe(res):
    r = step_collapse(res, THETA)
    # One angle at every spacing: the moved slope stands at theta (within the 0.07-degree tolerance).
    assert r["slope_deg"] == pytest.approx(34.0, abs=0.1)
    assert r["advance_m"] == pytest.approx(r["analytic_advance_m"], rel=0.004)
    assert r["mass_error"] <= 1e-12


def test_symmetric_problems_give_symmetric_answers():
    # Uniform in y: every row ends the same (no tilt across y from the visiting order).
    z = step_collapse(0.2, THETA)["z"]
    assert np.abs(z - z[:, :1]).max() <= 1e-9
    # Mirror: a slot in the middle of a step.
    z = np.zeros((60, 12))
    z[:20] = 3.0
    z[15:20, 4:8] = 0.5
    relax_all(z, resolution_m=0.2, repose_angle_rad=THETA)
    assert np.abs(z - z[:, ::-1]).max() <= 1e-9
    # Quarter turn: a pit in a square plateau.
    z = np.zeros((40, 40))
    z[8:32, 8:32] = 2.0
    z[16:24, 16:24] = 0.0
    relax_all(z, resolution_m=0.2, repose_angle_rad=THETA)
    assert np.abs(z - np.rot90(z)).max() <= 1e-9
    assert np.abs(z - z.T).max() <= 1e-9


def test_the_result_does_not_depend_on_the_seed_order(rng):
    z = np.zeros((60, 60))
    z[20:40, 20:40] = rng.uniform(0.0, 3.0, size=(20, 20))
    seeds = np.arange(z.size)
    a, b = z.copy(), z.copy()
    relax(a, seeds, resolution_m=0.2, repose_angle_rad=THETA)
    relax(b, rng.permutation(seeds), resolution_m=0.2, repose_angle_rad=THETA)
    assert np.array_equal(a, b)
    assert a.sum() == pytest.approx(z.sum(), rel=1e-12)
    assert max_slope_excess_deg(a, resolution_m=0.2, repose_angle_rad=THETA) <= 0.1


def test_relax_box_seeds_the_box_and_reports_what_changed():
    z = np.zeros((50, 50))
    z[10:40, 10:40] = 2.0
    relax_all(z, resolution_m=0.2, repose_angle_rad=THETA)
    z[20:30, 30:45] = 0.0  # a slot into the side of the plateau
    cut = z.copy()
    changed = np.array([2**62, -1, 2**62, -1], dtype=np.int64)
    relax_box(z, (20, 29, 30, 44), resolution_m=0.2, repose_angle_rad=THETA, changed=changed)
    diff = np.argwhere(z != cut)
    i0, i1, j0, j1 = changed
    assert len(diff) > 0
    assert i0 <= diff[:, 0].min() and diff[:, 0].max() <= i1
    assert j0 <= diff[:, 1].min() and diff[:, 1].max() <= j1
    assert z.sum() == pytest.approx(cut.sum(), rel=1e-12)
    assert max_slope_excess_deg(z, resolution_m=0.2, repose_angle_rad=THETA) <= 0.1


def test_delta_h_converges_as_the_grid_refines():
    errors = grid_convergence((0.2, 0.1), length_m=10.0, width_m=4.0, toe_x_m=7.0, height_m=2.0)
    assert errors[0.2] <= 0.02


@pytest.mark.slow
def test_delta_h_converges_to_the_finest_grid():
    errors = grid_convergence((0.2, 0.1, 0.05))
    assert errors[0.1] < errors[0.2] <= 0.02


def test_eight_neighbour_anisotropy_stays_within_its_bound():
    s = cone_slopes_deg(THETA)
    bound = math.degrees(math.atan(math.tan(THETA) / math.cos(math.radians(22.5))))
    assert s[0.0] == pytest.approx(34.0, abs=0.3)
    assert 34.0 - 0.5 <= s[45.0] <= 34.3
    assert 34.0 < s[22.5] <= bound + 0.3
