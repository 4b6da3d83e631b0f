"""How well a conversion of a simulated log recovers its ground truth.

Each converted episode is matched to the simulated event whose pre-scoop dwell it starts in. The
true pre- and post-scoop heights are resampled into the episode's own ROI frame (its ``roi_pose``,
relative to the store's ``world_origin_m``: a log in UTM coordinates is converted relative to a
float64 origin near its first pose) and compared with the stored ``height`` and ``height + delta_h``
(also relative to that origin) on the valid cells; the stored volume is compared with the true
volume where the event has a label.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wam.datagen.field_sim.log import truth_path
from wam.errors import InputError
from wam.geometry.grid import HeightGrid
from wam.geometry.roi import RoiFrame, resample_to_roi, roi_spec
from wam.schemas.store import SampleStore

__all__ = ["recovery_metrics"]


def recovery_metrics(bag: str | Path, store: str | Path) -> dict[str, float]:
    """Terrain and volume errors of the converted ``store`` against the truth of simulated ``bag``.

    Returns:
        ``pre_mae_m`` and ``post_mae_m`` (mean absolute height error over all valid cells of all
        episodes), ``pre_p95_m``, ``volume_mae_m3`` (stored vs true, labelled events),
        ``label_mae_m3`` (logged label vs true: the label noise itself), ``volume_max_z`` (largest
        error in units of the label's standard deviation), ``matched`` and ``events`` counts.
    """
    tp = truth_path(bag)
    if not tp.exists():
        raise InputError(f"field log {bag}: no ground truth beside it ({tp})")
    truth = np.load(tp)
    st = SampleStore.open(store)
    table = st.episodes_table()
    spec = roi_spec(st.roi_cells)
    res = float(truth["resolution_m"])
    arrays = st.load_all(["height", "delta_h", "valid", "volume", "volume_valid", "roi_pose"])
    # Poses and heights are stored relative to this world position (float64, the log's frame).
    origin = np.zeros(3)
    origin[:] = st.provenance.get("world_origin_m") or 0.0
    pre_err, post_err, vol_err, z_err, label_err = [], [], [], [], []
    t_scoop0 = truth["t_scoop0"]
    matched = 0
    for row in range(len(table["id"])):
        # The episode is the one true event whose scoop starts inside it (its pre-scoop dwell may
        # begin in the previous event's post-scoop dwell, where the loader stood between scoops).
        t0, t1 = float(table["t_start_s"][row]), float(table["t_end_s"][row])
        inside = np.flatnonzero((t_scoop0 >= t0) & (t_scoop0 <= t1))
        if inside.size != 1:
            continue
        e = int(inside[0])
        matched += 1
        k = int(table["first_sample"][row])
        pose = arrays["roi_pose"][k].astype(np.float64)
        frame = RoiFrame(origin[0] + pose[0], origin[1] + pose[1], pose[2])
        valid = arrays["valid"][k].astype(bool)
        height = origin[2] + arrays["height"][k].astype(np.float64)
        for name, errs, stored in (
            ("pre", pre_err, height),
            ("post", post_err, height + arrays["delta_h"][k]),
        ):
            grid = HeightGrid(
                truth[name][e].astype(np.float64), float(truth["x0_m"][e]), float(truth["y0_m"][e]), res
            )
            true_h, true_v = resample_to_roi(grid, frame, spec)
            both = valid & true_v.astype(bool)
            errs.append(np.abs(stored[both] - true_h[both]))
        if arrays["volume_valid"][k]:
            v_true = float(truth["volume_m3"][e])
            vol_err.append(abs(float(arrays["volume"][k]) - v_true))
            z_err.append(vol_err[-1] / float(truth["label_sigma_m3"][e]))
            label_err.append(abs(float(truth["label_m3"][e]) - v_true))
    pre = np.concatenate(pre_err) if pre_err else np.zeros(0)
    post = np.concatenate(post_err) if post_err else np.zeros(0)
    return {
        "events": len(t_scoop0),
        "matched": matched,
        "pre_mae_m": float(pre.mean()) if pre.size else float("nan"),
        "pre_p95_m": float(np.percentile(pre, 95)) if pre.size else float("nan"),
        "post_mae_m": float(post.mean()) if post.size else float("nan"),
        "valid_cells_per_event": float(pre.size / max(matched, 1)),
        "volume_mae_m3": float(np.mean(vol_err)) if vol_err else float("nan"),
        "label_mae_m3": float(np.mean(label_err)) if label_err else float("nan"),
        "volume_max_z": float(np.max(z_err)) if z_err else float("nan"),
    }
