"""Episodes of a sample store as a Rerun recording (``rerun-sdk``): what ``wam view`` shows.

Per scoop (timeline ``scoop``, the sample's ``step``), in the ROI frame placed in the world by the
sample's ``roi_pose``:

- ``world/roi/terrain``: the pre-scoop terrain as a mesh coloured by height (valid cells only);
- ``world/roi/sweep``: the sweep outline as 3-D lines on the terrain;
- ``world/roi/cut_floor``: the swept cells at the lowest cutting-edge height (``height - dig_depth``),
  the bucket path the store keeps (stores hold no bucket trajectory);
- ``world/roi/approach``: an arrow along the approach heading (+x of the ROI frame);
- ``images/height`` and ``images/delta_h``: the terrain and its change as colour-mapped images
  (x to the right, y up; delta_h on a symmetric blue-red scale, red = removed);
- ``scalars/volume`` (loaded volume, m^3, labelled samples) and ``scalars/remaining_ratio``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from wam.errors import InputError
from wam.geometry.roi import roi_spec
from wam.schemas.store import SampleStore

__all__ = ["record_episodes"]

_NAMES = ("height", "sweep", "dig_depth", "delta_h", "valid", "volume", "volume_valid", "remaining_ratio",
          "roi_pose", "step")


def _rerun():
    try:
        import rerun
    except ImportError:
        raise InputError("wam view needs rerun-sdk: pip install 'wam[view]'") from None
    return rerun


def _colours(values: np.ndarray, cmap: str, lo: float, hi: float) -> np.ndarray:
    """RGB uint8 of ``values`` on ``cmap`` over ``[lo, hi]``; NaN cells grey."""
    from matplotlib import colormaps

    t = np.clip((values - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)
    rgb = (colormaps[cmap](np.nan_to_num(t))[..., :3] * 255).astype(np.uint8)
    rgb[~np.isfinite(values)] = 128
    return rgb


def _terrain_mesh(height: np.ndarray, xs: np.ndarray, ys: np.ndarray):
    """Vertices at the cell centres and two triangles per 2 x 2 block of valid cells."""
    r = height.shape[0]
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    vertices = np.stack([gx, gy, np.nan_to_num(height)], axis=-1).reshape(-1, 3).astype(np.float32)
    ok = np.isfinite(height)
    quad = ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]
    i, j = np.nonzero(quad)
    a, b, c, d = i * r + j, (i + 1) * r + j, i * r + j + 1, (i + 1) * r + j + 1
    triangles = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.uint32)
    return vertices, triangles


def _outline(mask: np.ndarray, height: np.ndarray, xs: np.ndarray, ys: np.ndarray, res: float) -> list:
    """The sweep's outline as 3-D polylines on the terrain (the 0.5 contour of the mask)."""
    import contourpy

    if not mask.any():
        return []
    lines = contourpy.contour_generator(z=np.pad(mask.astype(float), 1)).lines(0.5)
    z = np.nan_to_num(height)
    out = []
    for line in lines:  # contourpy's (column, row) = (y index, x index) of the padded mask
        xi, yi = line[:, 1] - 1, line[:, 0] - 1
        ii = np.clip(np.rint(xi).astype(int), 0, mask.shape[0] - 1)
        jj = np.clip(np.rint(yi).astype(int), 0, mask.shape[1] - 1)
        out.append(np.stack([xs[0] + xi * res, ys[0] + yi * res, z[ii, jj] + 0.05], 1))
    return out


def record_episodes(
    store: SampleStore,
    *,
    episodes: list[int] | None = None,
    out: str | os.PathLike | None = None,
    spawn: bool = False,
) -> Path | None:
    """Log ``episodes`` (default: the first) of ``store`` to a Rerun recording.

    Args:
        store: The store to show.
        episodes: Episode ids; each becomes an entity subtree ``episode_<id>/``.
        out: Write the recording to this ``.rrd`` file.
        spawn: Open a Rerun viewer and stream to it (with ``out`` too, both).

    Returns:
        The ``.rrd`` path written, or None when only streamed to a viewer.
    """
    rr = _rerun()
    if out is None and not spawn:
        raise InputError("record_episodes needs out (an .rrd file) or spawn")
    table = store.episodes_table()
    ids = [int(e) for e in table["id"]]
    episodes = ids[:1] if episodes is None else [int(e) for e in episodes]
    unknown = sorted(set(episodes) - set(ids))
    if unknown:
        raise InputError(f"{store.path}: no episode {unknown[0]} (the store has {len(ids)} episodes, "
                         f"ids {ids[0]}..{ids[-1]})" if ids else f"{store.path}: the store has no episodes")
    spec = roi_spec(store.roi_cells)
    xs, ys = spec.cell_centers_local()
    res = store.resolution_m
    rec = rr.RecordingStream("wam", recording_id=f"{store.path.name}")
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
    if spawn:
        rec.spawn(connect=False)  # start a viewer; the sinks below stream to it
        rec.set_sinks(*([rr.FileSink(str(out))] if out is not None else []), rr.GrpcSink())
    else:
        rec.save(out)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for eid in episodes:
        e = ids.index(eid)
        first, n = int(table["first_sample"][e]), int(table["n_samples"][e])
        data = {name: store.read(name, slice(first, first + n)) for name in _NAMES}
        base = f"episode_{eid}"
        valid = data["valid"] == 1
        heights = np.where(valid, data["height"], np.nan)
        change = np.where(valid, data["delta_h"], np.nan)
        h_lo, h_hi = (float(np.nanmin(heights)), float(np.nanmax(heights))) if np.isfinite(heights).any() \
            else (0.0, 1.0)
        dmax = float(np.nanmax(np.abs(change))) if np.isfinite(change).any() else 1.0
        rec.log(f"{base}/world/roi/approach", rr.Arrows3D(origins=[[0, 0, 0]], vectors=[[2.0, 0, 0]],
                                                        colors=[[255, 200, 0]], labels=["approach"]),
                static=True)
        for k in range(n):
            rec.set_time("scoop", sequence=int(data["step"][k]))
            x, y, heading = (float(v) for v in data["roi_pose"][k])
            if spec.world_fixed or not np.isfinite([x, y, heading]).all():
                x, y, heading = 0.0, 0.0, 0.0
            rec.log(f"{base}/world/roi", rr.Transform3D(
                translation=[x, y, 0.0], rotation=rr.RotationAxisAngle(axis=[0, 0, 1], radians=heading)))
            h = heights[k]
            vertices, triangles = _terrain_mesh(h, xs, ys)
            rec.log(f"{base}/world/roi/terrain", rr.Mesh3D(
                vertex_positions=vertices, triangle_indices=triangles,
                vertex_colors=_colours(h, "viridis", h_lo, h_hi).reshape(-1, 3)))
            sweep = data["sweep"][k] == 1
            rec.log(f"{base}/world/roi/sweep", rr.LineStrips3D(_outline(sweep, h, xs, ys, res),
                                                             colors=[[255, 255, 255]]))
            i, j = np.nonzero(sweep & valid[k])
            floor = np.stack([xs[i], ys[j], h[i, j] - data["dig_depth"][k][i, j]], 1)
            rec.log(f"{base}/world/roi/cut_floor", rr.Points3D(floor, colors=[[255, 80, 0]], radii=0.04))
            # Images are rows = y (up), columns = x: transpose and flip the [x, y] arrays.
            height_rgb = _colours(h, "viridis", h_lo, h_hi)
            change_rgb = _colours(-change[k], "RdBu_r", -dmax, dmax)
            rec.log(f"{base}/images/height", rr.Image(height_rgb.transpose(1, 0, 2)[::-1]))
            rec.log(f"{base}/images/delta_h", rr.Image(change_rgb.transpose(1, 0, 2)[::-1]))
            if data["volume_valid"][k]:
                rec.log(f"{base}/scalars/volume", rr.Scalars(float(data["volume"][k])))
            if np.isfinite(data["remaining_ratio"][k]):
                rec.log(f"{base}/scalars/remaining_ratio", rr.Scalars(float(data["remaining_ratio"][k])))
    rec.flush()
    if out is not None:
        rec.disconnect()
    return out
