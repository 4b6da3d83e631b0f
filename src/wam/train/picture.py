"""A picture of a trained world model's predictions beside the truth: ``wam evaluate RUN --png FILE``.

One row per sample (evenly spaced over the split): pre-scoop height with the sweep's outline, the
true delta_h, the predicted delta_h on the same colour scale, and their difference; the row's label
gives the true and predicted loaded volume. :func:`prediction_tiles` gives the same panels without
axes as one RGB array, cheap enough for the image each training epoch adds to TensorBoard.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["draw_predictions", "prediction_tiles", "roi_axes", "roi_extent"]


def roi_extent(roi_cells: int) -> tuple[float, float, float, float]:
    """``imshow`` extent (x_min, x_max, y_min, y_max) [m] of an R x R ROI in its frame."""
    from wam.geometry.roi import roi_spec

    spec = roi_spec(int(roi_cells))
    return (spec.x_min_m, spec.x_min_m + spec.size_m, spec.y_min_m, spec.y_min_m + spec.size_m)


def roi_axes(ax: Any, roi_cells: int, *, labels: bool = True) -> None:
    """Axes in metres of the ROI frame and, for a local ROI, an arrow along the approach heading (+x)."""
    from wam.geometry.roi import roi_spec

    spec = roi_spec(int(roi_cells))
    ax.tick_params(labelsize=6)
    if labels:
        ax.set_xlabel("world x [m]" if spec.world_fixed else "x [m] (approach)", fontsize=7)
        ax.set_ylabel("world y [m]" if spec.world_fixed else "y [m]", fontsize=7)
    if not spec.world_fixed:
        x0, y0 = spec.x_min_m + 0.05 * spec.size_m, spec.y_min_m + 0.08 * spec.size_m
        ax.annotate("", xy=(x0 + 0.3 * spec.size_m, y0), xytext=(x0, y0),
                    arrowprops={"arrowstyle": "->", "color": "orange", "lw": 1.5})


def draw_predictions(run_dir: str | os.PathLike, store: Any, split: str, path: str | os.PathLike, *,
                     samples: int = 4, device: str | Any = "cpu") -> list[int]:
    """Draw ``samples`` samples of ``split`` with the run's predictions into a PNG at ``path``.

    Returns:
        The store indices drawn.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wam.errors import InputError
    from wam.train.checkpoint import WorldModel

    index = store.split_indices(split)
    if len(index) == 0:
        raise InputError(f"{store.path}: the {split} split is empty")
    k = max(1, min(samples, len(index)))
    pick = index[np.unique(np.linspace(0, len(index) - 1, k).round().astype(int))]
    inputs = ("height", "normals", "sweep", "dig_depth", "valid")
    labels = ("delta_h", "volume", "volume_valid", "episode")
    data = {name: store.read(name, pick) for name in (*inputs, *labels)}
    model = WorldModel.load(run_dir, device=device)
    pred_dh, pred_v = model.predict({name: data[name] for name in inputs})
    valid = data["valid"].astype(bool)
    true_dh = np.where(valid, data["delta_h"], np.nan)
    scale = float(np.nanmax(np.abs(true_dh))) if np.isfinite(true_dh).any() else 1.0
    extent = roi_extent(store.roi_cells)
    fig, axes = plt.subplots(len(pick), 4, figsize=(12, 3.0 * len(pick)), squeeze=False)
    titles = ("height H [m], sweep outlined", "true delta_h [m]", "predicted delta_h [m]",
              "predicted - true [m]")
    for row in range(len(pick)):
        # Arrays are [x, y]: transpose so x runs left to right and y upwards.
        panels = ((np.where(valid[row], data["height"][row], np.nan), {"cmap": "viridis"}),
                  (true_dh[row], {"cmap": "RdBu", "vmin": -scale, "vmax": scale}),
                  (pred_dh[row], {"cmap": "RdBu", "vmin": -scale, "vmax": scale}),
                  (pred_dh[row] - true_dh[row], {"cmap": "PuOr", "vmin": -scale / 2, "vmax": scale / 2}))
        for col, (img, kw) in enumerate(panels):
            ax = axes[row, col]
            image = ax.imshow(img.T, origin="lower", extent=extent, **kw)
            fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
            if col == 0:
                ax.contour(data["sweep"][row].T, levels=[0.5], colors="w", linewidths=0.8, origin="lower",
                           extent=extent)
            ax.set_title(titles[col] if row == 0 else "", fontsize=9)
            roi_axes(ax, store.roi_cells, labels=col > 0 and row == len(pick) - 1)
        truth = f"{data['volume'][row]:.2f}" if data["volume_valid"][row] else "-"
        axes[row, 0].set_ylabel(f"#{pick[row]} ep {data['episode'][row]}\nV true {truth}, "
                                f"pred {pred_v[row]:.2f} m^3", fontsize=8)
    fig.suptitle(f"{model.config.model} on {store.domain} ({split}): {os.fspath(run_dir)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return pick.tolist()


def prediction_tiles(model: Any, store: Any, split: str, *, samples: int = 2, cell_px: int = 4) -> np.ndarray:
    """The panels of :func:`draw_predictions` for ``model`` (a :class:`~wam.train.checkpoint.WorldModel`,
    possibly the one being trained) as an RGB image ``[rows * R * cell_px, 4 * R * cell_px, 3]`` (uint8).

    One row per sample: height (viridis), true and predicted delta_h (RdBu, one scale), their
    difference (PuOr, half that scale); x runs left to right and y upwards, invalid cells are black.
    """
    from matplotlib import colormaps

    index = store.split_indices(split)
    k = max(1, min(samples, len(index)))
    pick = index[np.unique(np.linspace(0, len(index) - 1, k).round().astype(int))]
    inputs = ("height", "normals", "sweep", "dig_depth", "valid")
    data = {name: store.read(name, pick) for name in (*inputs, "delta_h")}
    pred_dh, _ = model.predict({name: data[name] for name in inputs})
    valid = data["valid"].astype(bool)
    true_dh = np.where(valid, data["delta_h"], np.nan)
    scale = float(np.nanmax(np.abs(true_dh))) if np.isfinite(true_dh).any() else 1.0
    height = np.where(valid, data["height"], np.nan)
    h_lo, h_hi = (float(np.nanmin(height)), float(np.nanmax(height))) if valid.any() else (0.0, 1.0)

    def paint(values: np.ndarray, cmap: str, lo: float, hi: float) -> np.ndarray:
        unit = np.clip((values - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
        rgb = colormaps[cmap](np.nan_to_num(unit))[..., :3]
        rgb[~np.isfinite(values)] = 0.0
        return rgb[::-1]  # rows of the image: y upwards

    rows = []
    for i in range(len(pick)):
        panels = (paint(height[i].T, "viridis", h_lo, h_hi),
                  paint(true_dh[i].T, "RdBu", -scale, scale),
                  paint(pred_dh[i].T, "RdBu", -scale, scale),
                  paint((pred_dh[i] - true_dh[i]).T, "PuOr", -scale / 2, scale / 2))
        rows.append(np.concatenate(panels, axis=1))
    image = np.concatenate(rows, axis=0)
    image = np.repeat(np.repeat(image, cell_px, axis=0), cell_px, axis=1)
    return (image * 255).round().astype(np.uint8)
