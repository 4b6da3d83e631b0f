"""``wam inspect PATH``: what a sample store holds (counts per split, value ranges, norm, provenance).

With ``--png FILE`` it also draws K samples as rows of height, normals (as RGB), sweep, dig depth and
terrain change, each with a colour bar.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from wam.cli import options

COMMAND = "inspect"
HELP = "summarise a sample store: counts per split, value ranges, normalization, provenance, --png samples"
DESCRIPTION = (
    "Print a sample store's domain, ROI, sample and group (episode) counts per split, the value ranges of "
    "its arrays over valid cells, the normalization statistics from the train split and the provenance. "
    "--png FILE draws --samples K samples (evenly spaced) as rows of height, normals as RGB, sweep, dig "
    "depth and delta_h with colour bars."
)

# Arrays whose range is reported over valid cells (masked) or over samples.
_CELL_ARRAYS = ("height", "normals", "dig_depth", "delta_h")
_SAMPLE_ARRAYS = ("volume", "remaining_ratio")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="store directory")
    parser.add_argument("--png", metavar="FILE", help="draw a grid of samples into this PNG file")
    parser.add_argument("--samples", type=options.count(1), default=4, metavar="K",
                        help="samples to draw with --png")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress (a bar on a terminal, else a line every 30 s with rate and ETA)")


def summarize(store, *, progress: bool = True) -> dict:
    """Counts, ranges, norm and provenance of a :class:`~wam.schemas.store.SampleStore` (block by block)."""
    from wam.progress import progress_bar

    lo = {k: np.inf for k in (*_CELL_ARRAYS, *_SAMPLE_ARRAYS)}
    hi = {k: -np.inf for k in lo}
    valid_cells = swept_cells = cells = labelled = changed = outside = changed_outside = 0
    volume_sum = 0.0
    tau = store.tau_h_m
    block = store.chunk_samples * max(1, 2048 // max(1, store.chunk_samples))
    for start in progress_bar(range(0, store.n, block), desc="inspect", unit="block", leave=False,
                              disable=not progress):
        sl = slice(start, min(start + block, store.n))
        valid = store.read("valid", sl) == 1
        cells += valid.size
        valid_cells += int(valid.sum())
        sweep = store.read("sweep", sl) == 1
        swept_cells += int(sweep.sum())
        for name in _CELL_ARRAYS:
            a = store.read(name, sl)
            if name == "delta_h" and tau is not None:
                moved = valid & (np.abs(np.nan_to_num(a)) >= tau)
                changed += int(moved.sum())
                outside += int((valid & ~sweep).sum())
                changed_outside += int((moved & ~sweep).sum())
            v = a[np.broadcast_to(valid[:, None], a.shape)] if a.ndim == 4 else a[valid]
            v = v[np.isfinite(v)]
            if v.size:
                lo[name], hi[name] = min(lo[name], float(v.min())), max(hi[name], float(v.max()))
        vv = store.read("volume_valid", sl) == 1
        labelled += int(vv.sum())
        for name, sel in (("volume", vv), ("remaining_ratio", None)):
            a = store.read(name, sl)
            a = a[sel] if sel is not None else a
            a = a[np.isfinite(a)]
            if name == "volume":
                volume_sum += float(a.sum())
            if a.size:
                lo[name], hi[name] = min(lo[name], float(a.min())), max(hi[name], float(a.max()))
    ranges = {k: (None if not np.isfinite(lo[k]) else [lo[k], hi[k]]) for k in lo}
    prov = store.provenance
    return {
        "path": str(store.path),
        "domain": store.domain,
        "schema_version": store.attrs["schema_version"],
        "roi_cells": store.roi_cells,
        "roi_size_m": store.roi_size_m,
        "resolution_m": store.resolution_m,
        "chunk_samples": store.chunk_samples,
        "bucket_capacity_m3": store.bucket_capacity_m3,
        "tau_h_m": store.tau_h_m,
        "samples": store.n,
        "episodes": store.n_episodes,
        "splits": store.split_summary(),
        "split_method": store.attrs.get("split"),
        "valid_fraction": valid_cells / cells if cells else None,
        "swept_fraction": swept_cells / cells if cells else None,
        "labelled_volumes": labelled,
        # Data-quality checks: the share of valid cells that changed by tau_H or more, the share of
        # the cells outside the sweep that did (avalanching, creep, raster noise) and the mean fill.
        "changed_fraction": changed / valid_cells if valid_cells and tau is not None else None,
        "changed_outside_sweep_fraction": changed_outside / outside if outside else None,
        "mean_fill": (volume_sum / labelled / store.bucket_capacity_m3
                      if labelled and store.bucket_capacity_m3 else None),
        "ranges": ranges,
        "norm": store.norm,
        "provenance": {
            "generator": prov.get("generator"),
            "version": prov.get("version"),
            "seed": prov.get("seed"),
            "config_keys": sorted(prov["config"])
            if isinstance(prov.get("config"), dict)
            else prov.get("config"),
            "source_files": len(prov.get("source_files") or []),
        },
        "context_fields": store.attrs.get("context_fields", {}),
    }


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def _print(summary: dict) -> None:
    s = summary
    print(f"store       {s['path']}")
    print(f"domain      {s['domain']}  (schema {s['schema_version']})")
    print(
        f"ROI         R = {s['roi_cells']} cells, {s['roi_size_m']:g} m at {s['resolution_m']:g} m; "
        f"{s['chunk_samples']} samples per chunk"
    )
    print(f"bucket      C = {_fmt(s['bucket_capacity_m3'])} m^3   tau_H = {_fmt(s['tau_h_m'])} m")
    print(
        f"samples     {s['samples']} in {s['episodes']} episodes; valid cells {_fmt(s['valid_fraction'])}, "
        f"swept {_fmt(s['swept_fraction'])}, labelled volumes {s['labelled_volumes']}"
    )
    print(
        f"quality     changed (|delta_h| >= tau_H) {_fmt(s['changed_fraction'])} of valid cells, "
        f"{_fmt(s['changed_outside_sweep_fraction'])} of those outside the sweep; "
        f"mean fill {_fmt(s['mean_fill'])} of C"
    )
    print(f"split       {'':6} {'samples':>8} {'groups':>7}   ({s['split_method']})")
    for name, c in s["splits"].items():
        print(f"            {name:6} {c['samples']:8d} {c['groups']:7d}")
    print("ranges      (valid cells / labelled samples)")
    units = {
        "height": "m",
        "normals": "",
        "dig_depth": "m",
        "delta_h": "m",
        "volume": "m^3",
        "remaining_ratio": "",
    }
    for name, r in s["ranges"].items():
        text = "-" if r is None else f"[{r[0]:.4g}, {r[1]:.4g}] {units[name]}"
        print(f"            {name:16} {text}")
    norm = s["norm"]
    print(f"norm        from {norm.get('n_train_samples')} train samples")
    for c, name in enumerate(norm.get("channels", [])):
        print(f"            {name:10} mean {_fmt(norm['mean'][c]):>10}  std {_fmt(norm['std'][c]):>10}")
    print(
        f"            s_H {_fmt(norm.get('s_H'))} m   s_V {_fmt(norm.get('s_V'))} m^3 "
        f"({norm.get('s_V_source')})"
    )
    p = s["provenance"]
    print(
        f"provenance  {p['generator']} {p['version'] or ''} seed {p['seed']}; config {p['config_keys']}; "
        f"{p['source_files']} source files"
    )
    if s["context_fields"]:
        print(f"context     {', '.join(f'{k} ({v})' for k, v in s['context_fields'].items())}")


def draw_samples(store, path: str, *, k: int = 4) -> list[int]:
    """Draw ``k`` evenly spaced samples (height, normals RGB, sweep, dig depth, delta_h) into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wam.train.picture import roi_axes, roi_extent

    k = max(1, min(int(k), store.n))
    idx = np.unique(np.linspace(0, store.n - 1, k).round().astype(int)).tolist()
    data = {
        name: store.read(name, idx)
        for name in (
            "height",
            "normals",
            "sweep",
            "dig_depth",
            "delta_h",
            "episode",
            "split",
            "volume",
            "volume_valid",
        )
    }
    extent = roi_extent(store.roi_cells)
    fig, axes = plt.subplots(len(idx), 5, figsize=(15, 3.0 * len(idx)), squeeze=False)
    dmax = float(np.nanmax(np.abs(data["delta_h"]))) if np.isfinite(data["delta_h"]).any() else 1.0
    titles = ("height H [m]", "normals (n+1)/2 as RGB", "sweep m", "dig depth d [m]", "delta_h [m]")
    for row, i in enumerate(idx):
        # Arrays are [x, y]: transpose so x runs left to right and y upwards.
        panels = (
            (data["height"][row].T, {"cmap": "viridis"}),
            (
                np.nan_to_num((np.moveaxis(data["normals"][row], 0, -1).transpose(1, 0, 2) + 1) / 2, nan=1.0),
                None,
            ),
            (data["sweep"][row].T, {"cmap": "gray", "vmin": 0, "vmax": 1}),
            (data["dig_depth"][row].T, {"cmap": "magma"}),
            (data["delta_h"][row].T, {"cmap": "RdBu", "vmin": -dmax, "vmax": dmax}),
        )
        for col, (img, kw) in enumerate(panels):
            ax = axes[row, col]
            im = ax.imshow(
                np.clip(img, 0, 1) if kw is None else img, origin="lower", extent=extent, **(kw or {})
            )
            if kw is not None:
                fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
            ax.set_title(titles[col] if row == 0 else "", fontsize=9)
            roi_axes(ax, store.roi_cells, labels=col > 0 and row == len(idx) - 1)
        vol = f"V = {data['volume'][row]:.2f} m^3" if data["volume_valid"][row] else "V unlabelled"
        axes[row, 0].set_ylabel(
            f"#{i} ep {data['episode'][row]}\n{('train', 'val', 'test')[data['split'][row]]}, {vol}",
            fontsize=8,
        )
    fig.suptitle(f"{store.domain}: {store.path}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return idx


def run(args: argparse.Namespace) -> int:
    from wam.errors import InputError
    from wam.schemas.store import SampleStore

    store = SampleStore.open(args.path)
    summary = summarize(store, progress=options.progress(args))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print(summary)
    if args.png:
        if store.n == 0:
            raise InputError(f"{args.path}: the store has no samples to draw")
        drawn = draw_samples(store, args.png, k=args.samples)
        if not args.json:
            print(f"drew samples {drawn} into {args.png}")
    return 0
