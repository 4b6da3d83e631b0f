"""make_inputs / make_sample: the one place a scoop becomes a schema sample."""

from __future__ import annotations

import time

import numpy as np
import pytest

from wam.adapters.core import (
    SAMPLE_KEYS,
    make_inputs,
    make_inputs_batch,
    make_sample,
    make_samples_batch,
    stack_samples,
)
from wam.errors import InputError
from wam.geometry.bucket import Bucket
from wam.geometry.grid import workspace_grid
from wam.geometry.roi import roi_frame_for, roi_spec
from wam.geometry.trajectory import BucketTrajectory
from wam.schemas.sample import ARRAYS, array_shape


def _pile():
    xs = (np.arange(300) + 0.5) * 0.2
    x, y = np.meshgrid(xs, xs, indexing="ij")
    return workspace_grid(np.maximum(0.0, 4.0 - 0.6 * np.hypot(x - 30.0, y - 30.0)))


def _scoop(x_start=40.0, y=30.0, n=150):
    """Approach along -x towards the pile, cut 0.4 m into it, then lift."""
    x = np.linspace(x_start, x_start - 9.0, n)
    z = np.where(x > 36.0, 0.0, np.minimum(0.6 * (36.0 - x), 1.5))
    phase = np.where(x > 36.0, 0, 1)
    return BucketTrajectory(np.linspace(0, 12, n), np.c_[x, np.full(n, y), z], np.pi, 0.05, 0.0, phase)


@pytest.mark.parametrize("roi", ["roi5", "roi10", "global60"])
def test_sample_arrays_match_the_schema(roi):
    pre = _pile()
    post = pre.copy()
    post.z[160:175, 140:160] -= 0.3
    spec = roi_spec(roi)
    s = make_sample(pre, post, _scoop(), spec=spec, volume_m3=3.2, action=np.zeros(7), episode=4, step=2,
                    remaining_ratio=0.9)
    assert tuple(s) == SAMPLE_KEYS and "split" not in s
    for name, arr in s.items():
        assert arr.dtype == ARRAYS[name].dtype, name
        assert arr.shape == array_shape(ARRAYS[name], 1, spec.cells)[1:], name
    assert s["episode"] == 4 and s["step"] == 2 and s["volume"] == pytest.approx(3.2)
    assert s["sweep"].sum() > 0 and s["dig_depth"].max() > 0


def test_delta_h_valid_and_nan_conventions():
    pre = _pile()
    pre.z[190:200, 140:150] = np.nan  # unobserved before
    post = pre.copy()
    post.z[170:180, 145:155] -= 0.25  # a dug patch at x 34-36 m, y 29-31 m
    post.z[200:205, 160:170] = np.nan  # unobserved after
    tr = _scoop()
    s = make_sample(pre, post, tr, volume_m3=None, volume_valid=False, episode=0, step=0)
    valid = s["valid"].astype(bool)
    inv = ~valid
    assert inv.any() and valid.any()
    assert np.isnan(s["height"][inv]).all() and np.isnan(s["delta_h"][inv]).all()
    assert np.isnan(s["normals"][:, inv]).all()
    assert (s["sweep"][inv] == 0).all() and (s["dig_depth"][inv] == 0).all()
    assert np.isfinite(s["height"][valid]).all() and np.isfinite(s["normals"][:, valid]).all()
    assert s["volume"] == 0 and s["volume_valid"] == 0 and np.isnan(s["action"]).all()
    assert np.isnan(s["remaining_ratio"])
    # Cells whose bilinear stencil lies inside the dug patch changed by exactly -0.25 m.
    frame = roi_frame_for(tr, Bucket(), roi_spec("roi10"))
    c = frame.cell_centers_world(roi_spec("roi10"))
    inside = (c[..., 0] > 34.1) & (c[..., 0] < 35.9) & (c[..., 1] > 29.1) & (c[..., 1] < 30.9)
    assert inside.sum() > 10
    assert np.allclose(s["delta_h"][inside], -0.25, atol=1e-5)
    far = valid & ((c[..., 0] < 33.8) | (c[..., 0] > 36.2) | (c[..., 1] < 28.8) | (c[..., 1] > 31.2))
    assert np.allclose(s["delta_h"][far], 0.0, atol=1e-6)


def test_roi_pose_and_height_are_in_the_scoop_frame():
    pre = _pile()
    tr = _scoop()
    inp = make_inputs(pre, tr)
    assert np.allclose(inp["roi_pose"], [40.0, 30.0, np.pi], atol=1e-5)
    # Heading pi: local x runs towards -x, so the pile (centre at x = 30) rises along local x.
    xs, _ = roi_spec("roi10").cell_centers_local()
    centre_row = inp["height"][:, 25]
    expected = np.maximum(0.0, 4.0 - 0.6 * np.abs(40.0 - xs - 30.0))
    assert np.allclose(centre_row, expected, atol=0.08)  # bilinear across the cone's kink: < res * slope


def test_batch_equals_single_and_stacking():
    pre = _pile()
    trs = [_scoop(x_start=40.0 + k, y=29.0 + 0.5 * k) for k in range(5)]
    batch = make_inputs_batch(pre, trs)
    for k, tr in enumerate(trs):
        one = make_inputs(pre, tr)
        for key in one:
            np.testing.assert_array_equal(batch[key][k], one[key])
    samples = [make_sample(pre, pre, tr, volume_m3=1.0, episode=1, step=k) for k, tr in enumerate(trs)]
    stacked = stack_samples(samples)
    for name, arr in stacked.items():
        assert arr.shape == array_shape(ARRAYS[name], 5, 50), name
        assert arr.dtype == ARRAYS[name].dtype
    assert np.array_equal(stacked["step"], np.arange(5))


def test_bad_input_is_one_clear_error():
    pre = _pile()
    tr = _scoop()
    with pytest.raises(InputError, match="loaded volume"):
        make_sample(pre, pre, tr, volume_m3=float("nan"), episode=0, step=0)
    with pytest.raises(InputError, match="action must have 7"):
        make_sample(pre, pre, tr, volume_m3=1.0, action=np.zeros(3), episode=0, step=0)
    bad = _scoop()
    bad.t_s = bad.t_s[::-1].copy()
    with pytest.raises(InputError, match="time goes backwards"):
        make_inputs(pre, bad)
    with pytest.raises(InputError, match="no samples"):
        stack_samples([])


def test_cost_per_scoop_is_about_a_millisecond():
    pre, post, tr = _pile(), _pile(), _scoop()
    make_sample(pre, post, tr, volume_m3=1.0, episode=0, step=0)  # compile / warm caches
    n = 50
    t0 = time.process_time()
    for k in range(n):
        make_sample(pre, post, tr, volume_m3=1.0, episode=0, step=k)
    per_scoop = (time.process_time() - t0) / n
    # ~0.6 ms of CPU on the 2-core CI box; the bound leaves room for a loaded machine.
    assert per_scoop < 10e-3


def test_samples_batch_equals_make_sample_bit_for_bit():
    # Scoops with their own pre/post grids of different extents (windows), headings and NaN holes.
    full = _pile()
    pres, posts, trs = [], [], []
    for k in range(9):
        tr = _scoop(x_start=40.0 + 0.3 * k, y=27.0 + 0.7 * k)
        tr.heading_rad = tr.heading_rad + 0.04 * (k - 4)
        i0, j0 = 165 + k, 100 + 4 * k  # the local ROIs reach past the windows' low-x edge
        pre = workspace_grid(full.z.copy())
        pre = type(pre)(pre.z[i0:i0 + 80 + k, j0:j0 + 70 + 2 * k].copy(), i0 * 0.2, j0 * 0.2, 0.2)
        post = pre.copy()
        post.z[20:30, 20:40] -= 0.1 * (k + 1)
        if k % 3 == 0:
            post.z[10:14, 30:34] = np.nan
        pres.append(pre)
        posts.append(post)
        trs.append(tr)
    volumes = [0.5 * k for k in range(9)]
    actions = [np.full(7, 0.1 * k) if k % 2 else None for k in range(9)]
    ratios = [1.0 - 0.05 * k for k in range(9)]
    for roi in ("roi5", "roi10"):
        batch = make_samples_batch(pres, posts, trs, spec=roi, volumes_m3=volumes, actions=actions,
                                   episodes=3, steps=range(9), remaining_ratios=ratios)
        for k in range(9):
            one = make_sample(pres[k], posts[k], trs[k], spec=roi, volume_m3=volumes[k], action=actions[k],
                              episode=3, step=k, remaining_ratio=ratios[k])
            assert set(one) == set(batch)
            for key, arr in one.items():
                assert batch[key].dtype == arr.dtype, key
                np.testing.assert_array_equal(batch[key][k], arr, err_msg=key)
        assert batch["sweep"].sum() > 0 and (batch["valid"] == 0).any() and batch["valid"].any()
        assert np.isnan(batch["action"][0]).all() and batch["action"][1, 0] == pytest.approx(0.1)


def test_samples_batch_rejects_bad_input_clearly():
    pre, tr = _pile(), _scoop()
    with pytest.raises(InputError, match="posts has 1 entries for 2"):
        make_samples_batch([pre, pre], [pre], [tr, tr], volumes_m3=[1.0, 1.0], episodes=0, steps=[0, 1])
    with pytest.raises(InputError, match="loaded volume"):
        make_samples_batch([pre, pre], [pre, pre], [tr, tr], volumes_m3=[1.0, -1.0], episodes=0, steps=[0, 1])
    with pytest.raises(InputError, match="no scoops"):
        make_samples_batch([], [], [], volumes_m3=[], episodes=0, steps=[])
