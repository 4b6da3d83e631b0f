"""Synthetic, self-consistent episodes of the sample schema, for tests of every package (numpy only).

:func:`synthetic_episode` digs a smooth random mound scoop after scoop: each scoop sweeps a straight
band of the bucket's width along x and cuts the terrain down to a cutting plane, so ``dig_depth`` is
the height above that plane inside the sweep (0 outside), ``delta_h = -dig_depth`` (the removed
material), the next scoop sees the lowered terrain, the loaded volume is the removed bulk volume
(capped at 1.4 C) and the normals come from central differences of the height. A random corner of the
ROI is unobserved (``valid = 0``, NaN heights, normals and ``delta_h``, 0 sweep and dig depth), as the
architecture's invalid-cell contract says. The data are plausible, not physical: use a simulator for
physics.
"""

from __future__ import annotations

import numpy as np

from wam.geometry.normals import surface_normals

__all__ = ["synthetic_context", "synthetic_episode", "write_synthetic_store"]


def synthetic_episode(
    rng: np.random.Generator,
    n: int,
    roi_cells: int,
    *,
    resolution_m: float = 0.2,
    episode_id: int = 0,
    bucket_capacity_m3: float = 6.0,
    bucket_width_m: float = 2.5,
    invalid_corner: bool = True,
) -> dict[str, np.ndarray]:
    """An episode of ``n`` scoops on an R x R grid (R = ``roi_cells``): every schema array but ``split``."""
    r = int(roi_cells)
    size = r * resolution_m
    centres = (np.arange(r) + 0.5) * resolution_m
    x, y = np.meshgrid(centres, centres, indexing="ij")
    # A mound of random height and spread plus two smaller bumps: smooth, heights in metres.
    peak = rng.uniform(1.5, 3.0)
    h = peak * np.exp(
        -((x - rng.uniform(0.4, 0.6) * size) ** 2 + (y - rng.uniform(0.4, 0.6) * size) ** 2)
        / (2 * (rng.uniform(0.25, 0.4) * size) ** 2)
    )
    for _ in range(2):
        h += rng.uniform(0.1, 0.4) * np.exp(
            -((x - rng.uniform(0, size)) ** 2 + (y - rng.uniform(0, size)) ** 2) / (2 * (0.1 * size) ** 2)
        )
    valid = np.ones((r, r), dtype=np.uint8)
    if invalid_corner:
        k = max(1, r // 6)
        ci, cj = rng.integers(0, 2, size=2)
        valid[
            (slice(0, k) if ci == 0 else slice(r - k, r)), (slice(0, k) if cj == 0 else slice(r - k, r))
        ] = 0
    on = valid == 1
    cell_area = resolution_m * resolution_m
    initial = float(h[on].sum() * cell_area)

    out = {
        name: []
        for name in (
            "height",
            "normals",
            "sweep",
            "dig_depth",
            "delta_h",
            "valid",
            "volume",
            "volume_valid",
            "action",
            "remaining_ratio",
            "roi_pose",
        )
    }
    for _ in range(n):
        half_w = 0.5 * min(bucket_width_m, 0.8 * size)
        yc = rng.uniform(half_w, size - half_w)
        x0 = rng.uniform(0.0, 0.3 * size)
        x1 = x0 + rng.uniform(0.3, 0.6) * size
        sweep = ((np.abs(y - yc) <= half_w) & (x >= x0) & (x <= x1) & on).astype(np.uint8)
        # The lip runs at a cutting plane below the highest swept cell, never deeper than the 0.55 m
        # maximum cutting depth of Table I.
        z_cut = max(0.0, float(h[sweep == 1].max()) - rng.uniform(0.2, 0.55)) if sweep.any() else 0.0
        dig = np.where(sweep == 1, np.maximum(h - z_cut, 0.0), 0.0)
        removed = float(dig.sum() * cell_area)
        normals = surface_normals(h, resolution_m)
        out["height"].append(np.where(on, h, np.nan))
        out["normals"].append(np.where(on[None], normals, np.nan))
        out["sweep"].append(sweep)
        out["dig_depth"].append(dig)
        out["delta_h"].append(np.where(on, -dig, np.nan))
        out["valid"].append(valid)
        labelled = rng.random() < 0.9
        out["volume"].append(min(removed, 1.4 * bucket_capacity_m3) if labelled else 0.0)
        out["volume_valid"].append(1 if labelled else 0)
        out["action"].append(rng.uniform(-1.0, 1.0, size=7))
        out["remaining_ratio"].append(float(h[on].sum() * cell_area) / initial if initial > 0 else np.nan)
        out["roi_pose"].append([rng.uniform(0, 60), rng.uniform(0, 60), rng.uniform(-np.pi, np.pi)])
        h = h - dig
    dtypes = {"sweep": np.uint8, "valid": np.uint8, "volume_valid": np.uint8}
    arrays = {k: np.asarray(v, dtype=dtypes.get(k, np.float32)) for k, v in out.items()}
    arrays["episode"] = np.full(n, episode_id, dtype=np.int32)
    arrays["step"] = np.arange(n, dtype=np.int32)
    return arrays


def synthetic_context(episode_id: int) -> dict:
    """A per-episode context (a pile geometry id and a nested material parameter)."""
    return {"geometry_id": f"pile-{episode_id % 3}", "material": {"friction_deg": 30.0 + episode_id}}


def write_synthetic_store(
    path,
    *,
    n_episodes: int = 6,
    n: int = 4,
    roi_cells: int = 16,
    seed: int = 7,
    bucket_capacity_m3: float | None = 6.0,
    context: bool = True,
    **writer_options,
) -> None:
    """Write (or complete) a store of ``n_episodes`` synthetic episodes of ``n`` scoops each.

    Episode ``e`` is ``synthetic_episode(default_rng([seed, e]), ...)``: the same bytes in every process,
    so an interrupted and resumed run can be compared with an uninterrupted one.
    """
    from wam.schemas.store import StoreWriter  # zarr only where a store is written

    with StoreWriter(path, domain="synthetic", roi_cells=roi_cells, bucket_capacity_m3=bucket_capacity_m3,
                     tau_h_m=0.02, provenance={"generator": "wam.schemas.synthetic", "seed": seed},
                     **writer_options) as w:
        for eid in range(n_episodes):
            if eid in w.committed_episodes:
                continue
            ep = synthetic_episode(np.random.default_rng([seed, eid]), n, roi_cells, episode_id=eid,
                                   bucket_capacity_m3=bucket_capacity_m3 or 6.0)
            w.append_episode(eid, ep, context=synthetic_context(eid) if context else None)
