"""The fast relaxation kernel against a plain reference: the same heights to the bit.

The reference is the straightforward synchronous scheme (each part's receiver stored, every feeder
count reset per donor, a branch per direction); the kernel in :mod:`wam.datagen.minslope.relax`
reorganises only the bookkeeping, so every height, the shed count and the changed box must match
exactly, on real scoops and on edge-touching, rough terrains.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest

from wam.datagen.minslope import relax as fast
from wam.datagen.minslope.relax import relax, relax_all, relax_box, talus_heights

THETA = math.radians(34.0)
RES = 0.2


@nb.njit(cache=True)
def _reference_kernel(z, seeds, talus_axis, talus_diag, tol, max_visits, di, dj, changed):  # pragma: no cover
    # ``changed`` (i_min, i_max, j_min, j_max) is widened to every cell whose height changed.
    # Cells are flat indices into ``zf``; only cells on the grid's edge need (i, j) (the mirror),
    # the others reach their neighbours by fixed offsets, with no division per visit.
    nx, ny = z.shape
    n = nx * ny
    zf = z.reshape(n)
    offset = np.empty(8, dtype=np.int64)
    talus = np.empty(8)
    for k in range(8):
        offset[k] = di[k] * ny + dj[k]
        talus[k] = talus_axis if k < 4 else talus_diag
    edge = np.zeros(n, dtype=np.bool_)
    for i in range(nx):
        edge[i * ny] = True
        edge[i * ny + ny - 1] = True
    for j in range(ny):
        edge[j] = True
        edge[(nx - 1) * ny + j] = True
    stamp = np.full(n, -1, dtype=np.int64)  # round in which a cell was last queued
    shed = np.zeros(n, dtype=np.bool_)  # cells that shed at least once
    active = np.empty(n, dtype=np.int64)
    queued = np.empty(n, dtype=np.int64)
    donors = np.empty(n, dtype=np.int64)
    parts = np.empty((n, 8))
    target = np.empty((n, 8), dtype=np.int64)  # flat index of each part's receiver
    feeders = np.zeros(n, dtype=np.int32)  # parts a cell receives in the current round
    near = np.empty(9, dtype=np.int64)
    na = 0
    for k in range(seeds.shape[0]):
        c = seeds[k]
        if c >= 0 and c < n and stamp[c] != 0:
            stamp[c] = 0
            active[na] = c
            na += 1
    # Seeds in index order: every later order follows from the heights, so the same seed set gives
    # the same result to the bit, whatever order the caller listed it in.
    active[:na].sort()
    visits = 0
    sheds = 0
    rnd = 0
    while na > 0 and visits < max_visits:
        rnd += 1
        visits += na
        # Every shed of the round from the heights at its start.
        nd = 0
        for a in range(na):
            c = active[a]
            zc = zf[c]
            emax = 0.0
            esum = 0.0
            on_edge = edge[c]
            if on_edge:
                i = c // ny
                j = c - i * ny
            for k in range(8):
                if on_edge:
                    # The edge is a mirror: the neighbour outside is the cell's image inside.
                    r = min(max(i + di[k], 0), nx - 1) * ny + min(max(j + dj[k], 0), ny - 1)
                else:
                    r = c + offset[k]
                e = zc - zf[r] - talus[k]
                if e > 0.0:
                    esum += e
                    if e > emax:
                        emax = e
                    parts[nd, k] = e
                    target[nd, k] = r
                else:
                    parts[nd, k] = 0.0
            if emax <= tol:
                continue
            # Shed just enough that the steepest downhill neighbour would end at the talus; with the
            # proportional sharing every other one then ends at or below it (one receiver: emax / 2).
            share = emax / (esum + emax)
            for k in range(8):
                if parts[nd, k] > 0.0:
                    parts[nd, k] *= share
                    feeders[target[nd, k]] += 1
            donors[nd] = c
            nd += 1
        # Apply them together.
        for a in range(nd):
            c = donors[a]
            given = 0.0
            for k in range(8):
                p = parts[a, k]
                if p > 0.0:
                    r = target[a, k]
                    p = p / feeders[r]
                    zf[r] += p
                    given += p
            zf[c] -= given
            shed[c] = True
        sheds += nd
        # Next round: the cells within one cell of a donor (its receivers among them).
        nq = 0
        for a in range(nd):
            c = donors[a]
            m = 1
            near[0] = c
            if edge[c]:
                i = c // ny
                j = c - i * ny
                for k in range(8):
                    ii = i + di[k]
                    jj = j + dj[k]
                    if ii >= 0 and ii < nx and jj >= 0 and jj < ny:
                        near[m] = ii * ny + jj
                        m += 1
            else:
                for k in range(8):
                    near[m] = c + offset[k]
                    m += 1
            for q in range(m):
                cc = near[q]
                feeders[cc] = 0
                if stamp[cc] != rnd:
                    stamp[cc] = rnd
                    queued[nq] = cc
                    nq += 1
        active, queued = queued, active
        na = nq
    # What changed: the donors and the ring around them.
    i_min, i_max, j_min, j_max = changed[0], changed[1], changed[2], changed[3]
    for c in range(n):
        if shed[c]:
            i = c // ny
            j = c - i * ny
            i_min = min(i_min, i - 1)
            i_max = max(i_max, i + 1)
            j_min = min(j_min, j - 1)
            j_max = max(j_max, j + 1)
    changed[0] = max(i_min, 0)
    changed[1] = min(i_max, nx - 1)
    changed[2] = max(j_min, 0)
    changed[3] = min(j_max, ny - 1)
    return sheds, na


def _reference(z, seeds, *, resolution_m, repose_angle_rad):
    ta, td = talus_heights(resolution_m, repose_angle_rad)
    box = np.array([2**62, -1, 2**62, -1], dtype=np.int64)
    seeds = np.ascontiguousarray(seeds, dtype=np.int64)
    tol = 1.25e-3 * resolution_m
    sheds, left = _reference_kernel(z, seeds, ta, td, tol, 500_000_000, fast._DI, fast._DJ, box)
    assert left == 0
    return sheds, box


def _same(z_before, seeds):
    a, b = z_before.copy(), z_before.copy()
    box = np.array([2**62, -1, 2**62, -1], dtype=np.int64)
    sheds = relax(a, seeds, resolution_m=RES, repose_angle_rad=THETA, changed=box)
    ref_sheds, ref_box = _reference(b, seeds, resolution_m=RES, repose_angle_rad=THETA)
    assert sheds > 0 and sheds == ref_sheds
    assert np.array_equal(a.view(np.int64), b.view(np.int64))  # bit for bit, signs of zero included
    assert np.array_equal(box, ref_box)


def _box_seeds(z, i0, i1, j0, j1):
    nx, ny = z.shape
    ii, jj = np.meshgrid(np.arange(max(i0 - 1, 0), min(i1 + 1, nx - 1) + 1),
                         np.arange(max(j0 - 1, 0), min(j1 + 1, ny - 1) + 1), indexing="ij")
    return (ii * ny + jj).ravel()


def test_a_rough_pile_relaxes_to_the_same_bits():
    # Every cell seeded, the pile against two edges of the grid (the mirror) and rough on top.
    rng = np.random.default_rng(7)
    x, y = np.meshgrid(np.arange(70) * RES, np.arange(50) * RES, indexing="ij")
    z = np.clip(4.0 - 0.9 * np.hypot(x - 2.0, y - 9.0), 0.0, None) + rng.uniform(0.0, 0.3, size=x.shape)
    _same(z, np.arange(z.size))


@pytest.mark.parametrize("slot", [(20, 29, 30, 44), (0, 12, 0, 49), (35, 44, 5, 14)])
def test_cuts_into_a_relaxed_pile_relax_to_the_same_bits(slot):
    z = np.zeros((60, 50))
    z[5:55, 8:42] = 2.5
    relax_all(z, resolution_m=RES, repose_angle_rad=THETA)
    i0, i1, j0, j1 = slot
    z[i0 : i1 + 1, j0 : j1 + 1] *= 0.3  # a cut (one reaching the grid's edges)
    _same(z, _box_seeds(z, *slot))


def test_real_scoops_relax_to_the_same_bits(monkeypatch):
    # The environment's own cuts: each scoop's post-cut terrain, relaxed by both kernels.
    from wam.datagen.minslope import MATERIALS, MinSlopeEnv, geometries
    from wam.datagen.minslope import env as env_module
    from wam.datagen.minslope.behaviour import BehaviourPolicy

    checked = []

    def checked_relax_box(z, box, **options):
        ref = z.copy()
        moved = relax_box(z, box, **options)
        ref_sheds, _ = _reference(ref, _box_seeds(z, *box), **options)
        checked.append(moved == ref_sheds and np.array_equal(z.view(np.int64), ref.view(np.int64)))
        return moved

    monkeypatch.setattr(env_module, "relax_box", checked_relax_box)
    env = MinSlopeEnv(geometries("train")[1], MATERIALS["gravel"], seed=3, max_scoops=3)
    policy, rng = BehaviourPolicy(), np.random.default_rng(0)
    while not env.done:
        env.step(policy(env, rng)[0])
    assert len(checked) == 3 and all(checked)
