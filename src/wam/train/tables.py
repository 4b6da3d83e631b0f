"""The paper's prediction tables from evaluated run folders: markdown, CSV and (ablations) PNG charts.

Each run folder contributes the ``metrics_<split>.json`` written by :func:`wam.train.evaluate.evaluate_run`.
Four kinds, each with the paper's figures beside ours where the paper has them:

- ``arch``: the architecture table (paper label ``tab:arch``): terrain MAE, IoU, parameters, batch-5
  latency per model.
- ``spatial``: the spatial-support table (``tab:prediction``): ROI-5, ROI-10, Global-60 with changed
  MAE, IoU, volume MAE and batch-1 latency.
- ``inputs``: the input ablation (``fig:input``): terrain MAE, changed MAE, IoU, volume MAE for H,
  H+N, H+A, H+N+A. The paper gives relative changes only; they are compared in a second table.
- ``cross-domain``: the domain table (``tab:multisim``): domain, train N, test N, terrain MAE, IoU,
  volume MAE, one row per run/store, with the model-free baselines of each row's split beside it.

The paper's latencies were measured on an RTX 3070 Laptop GPU; ours on the device in each JSON.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wam.errors import InputError

__all__ = [
    "KINDS",
    "PAPER_ARCH",
    "PAPER_CROSS_DOMAIN",
    "PAPER_INPUT_CHANGES",
    "PAPER_SPATIAL",
    "Table",
    "build_table",
    "load_run_metrics",
    "write_table",
]

KINDS = ("arch", "spatial", "inputs", "cross-domain")

# tab:arch (MinSlope validation): terrain MAE mm, IoU, parameters M, batch-5 latency ms (RTX 3070 Laptop).
PAPER_ARCH: dict[str, tuple[float, float, float, float]] = {
    "unet": (4.891, 0.909, 1.98, 1.424),
    "resunet": (5.021, 0.905, 2.82, 1.744),
    "dignet-s": (4.589, 0.914, 2.11, 2.209),
    "dignet-l": (4.237, 0.928, 10.48, 4.280),
    "terrain-jepa": (4.229, 0.926, 12.91, 4.725),
}
ARCH_NAMES = {"unet": "U-Net", "resunet": "ResUNet", "dignet-s": "DigNet++ S", "dignet-l": "DigNet++ L",
              "terrain-jepa": "Terrain-JEPA"}

# tab:prediction (MinSlope validation): changed MAE mm, IoU, volume MAE m^3, batch-1 latency ms.
PAPER_SPATIAL: dict[int, tuple[str, float, float, float, float]] = {
    25: ("ROI-5", 33.41, 0.87, 0.47, 3.33),
    50: ("ROI-10", 19.03, 0.93, 0.31, 3.65),
    300: ("Global-60", 23.74, 0.87, 0.36, 23.73),
}

# fig:input, as the text states it: relative change of (terrain MAE, changed MAE, IoU [absolute],
# volume MAE) from one input set to another. Negative = lower error.
PAPER_INPUT_CHANGES: dict[tuple[str, str], dict[str, float]] = {
    ("H", "H+A"): {"terrain_mae_m": -0.4320, "changed_mae_m": -0.4160, "volume_mae_m3": -0.5131},
    ("H+A", "H+N+A"): {"terrain_mae_m": -0.0515, "changed_mae_m": -0.0447, "changed_iou": +0.005,
                       "volume_mae_m3": -0.0158},
}
INPUT_ORDER = ("H", "H+N", "H+A", "H+N+A")

# tab:multisim: train N, test N, terrain MAE m, IoU, volume MAE m^3.
PAPER_CROSS_DOMAIN: dict[str, tuple[str, int, int, float, float, float]] = {
    "minslope": ("MinSlope", 72241, 25014, 0.004, 0.928, 0.312),
    "chrono": ("Chrono", 506, 127, 0.048, 0.695, 0.218),
    "isaac": ("Isaac Sim", 1672, 188, 0.004, 0.692, 0.066),
    "mpm": ("Newton MPM", 662, 142, 0.001, 0.641, 0.003),
    "field": ("Field logs (paper: real loader)", 1015, 130, 0.054, 0.640, 0.148),
}
_DOMAIN_ALIASES = {"minslope": "minslope", "chrono": "chrono", "isaac": "isaac", "isaacsim": "isaac",
                   "mpm": "mpm", "newton": "mpm", "newton-mpm": "mpm", "field": "field", "real": "field",
                   "real-loader": "field", "loader": "field", "dem": "isaac"}


@dataclass
class Table:
    """A rendered table: column names, rows of values, notes printed under it."""

    title: str
    columns: list[str]
    rows: list[list[Any]]
    notes: list[str]

    def markdown(self) -> str:
        lines = [f"### {self.title}", "", "| " + " | ".join(self.columns) + " |",
                 "|" + "|".join(" --- " for _ in self.columns) + "|"]
        lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in self.rows]
        if self.notes:
            lines += [""] + [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def write_csv(self, path: str | os.PathLike) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns)
            w.writerows([["" if _missing(v) else v for v in row] for row in self.rows])


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _fmt(v: Any) -> str:
    if _missing(v):
        return "-"
    if isinstance(v, float):
        if v != 0 and abs(v) < 0.01:
            return f"{v:.4f}"
        return f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}"
    if isinstance(v, int) and abs(v) >= 10000:
        return f"{v:,}"
    return str(v)


def load_run_metrics(run: str | os.PathLike, *, split: str | None = None,
                     prefer: Sequence[str] = ("val", "test")) -> dict[str, Any]:
    """The metrics JSON of a run folder (or a metrics JSON file itself).

    Args:
        run: Run folder or ``metrics_*.json`` path.
        split: Which split's metrics; default the first of ``prefer`` present.
        prefer: Split preference when ``split`` is None.

    Raises:
        InputError: No metrics file, or an unreadable one.
    """
    path = Path(run)
    if path.is_dir():
        names = [split] if split else list(prefer)
        found = [path / f"metrics_{s}.json" for s in names if (path / f"metrics_{s}.json").exists()]
        if not found:
            raise InputError(f"{path}: no metrics_{'/'.join(names)}.json (run `wam evaluate {path}` first)")
        path = found[0]
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: unreadable metrics JSON ({err})") from err
    for key in ("model", "inputs", "roi_cells"):
        if key not in record:
            raise InputError(f"{path}: metrics JSON lacks {key!r}")
    record["_path"] = os.fspath(path)
    return record


def _mm(v: Any) -> float | None:
    return None if _missing(v) else float(v) * 1e3


def _rel(new: Any, old: Any) -> float | None:
    if _missing(new) or _missing(old) or float(old) == 0:
        return None
    return (float(new) - float(old)) / float(old)


def _arch(records: list[dict[str, Any]]) -> Table:
    rows = []
    for r in records:
        p = PAPER_ARCH.get(r["model"], (None,) * 4)
        params = r.get("parameters")
        rows.append([ARCH_NAMES.get(r["model"], r["model"]), _mm(r.get("terrain_mae_m")), p[0],
                     r.get("changed_iou"), p[1], None if params is None else params / 1e6, p[2],
                     r.get("latency_b5_ms"), p[3]])
    devices = sorted({str(r.get("device")) for r in records})
    return Table("World-model architectures (MinSlope)",
                 ["Model", "Terrain MAE (mm)", "paper", "IoU", "paper", "Parameters (M)", "paper",
                  "Batch-5 latency (ms)", "paper"], rows,
                 [f"ours: {_splits(records)} split; latency: median FP32 model-only forward on "
                  f"{', '.join(devices)}; the paper's on an RTX 3070 Laptop GPU"])


def _spatial(records: list[dict[str, Any]]) -> Table:
    rows = []
    for r in sorted(records, key=lambda r: int(r["roi_cells"])):
        p = PAPER_SPATIAL.get(int(r["roi_cells"]), (f"{r['roi_cells']} cells", None, None, None, None))
        rows.append([p[0], _mm(r.get("changed_mae_m")), p[1], r.get("changed_iou"), p[2],
                     r.get("volume_mae_m3"), p[3], r.get("latency_b1_ms"), p[4], r.get("train_n")])
    devices = sorted({str(r.get("device")) for r in records})
    return Table("Spatial support (MinSlope)",
                 ["Scope", "Change MAE (mm)", "paper", "IoU", "paper", "Volume MAE (m^3)", "paper",
                  "t1 (ms)", "paper", "train N"], rows,
                 [f"ours: {_splits(records)} split; t1: median FP32 batch-1 forward on {', '.join(devices)}; "
                  "the paper's on an RTX 3070 Laptop GPU"])


def _inputs(records: list[dict[str, Any]]) -> tuple[Table, Table]:
    by = {r["inputs"]: r for r in records}
    order = [k for k in INPUT_ORDER if k in by] + sorted(set(by) - set(INPUT_ORDER))
    rows = [[k, _mm(by[k].get("terrain_mae_m")), _mm(by[k].get("changed_mae_m")), by[k].get("changed_iou"),
             by[k].get("volume_mae_m3")] for k in order]
    main = Table("Input ablation (MinSlope, fixed ROI)",
                 ["Inputs", "Terrain MAE (mm)", "Changed MAE (mm)", "IoU", "Volume MAE (m^3)"], rows,
                 [f"ours: {_splits(records)} split; H height, N normals, A sweep and dig depth"])
    comp_rows = []
    labels = {"terrain_mae_m": "terrain MAE", "changed_mae_m": "changed MAE", "changed_iou": "IoU (abs.)",
              "volume_mae_m3": "volume MAE"}
    for (a, b), paper in PAPER_INPUT_CHANGES.items():
        for key, label in labels.items():
            ours = None
            if a in by and b in by:
                if key == "changed_iou":
                    ia, ib = by[a].get(key), by[b].get(key)
                    ours = None if _missing(ia) or _missing(ib) else float(ib) - float(ia)
                else:
                    ours = _rel(by[b].get(key), by[a].get(key))
            comp_rows.append([f"{a} -> {b}", label, _pct(ours, key), _pct(paper.get(key), key)])
    comp = Table("Input ablation: changes between input sets",
                 ["Change", "Metric", "ours", "paper"], comp_rows,
                 ["relative change of the error (negative: lower error); IoU as an absolute difference"])
    return main, comp


def _pct(v: float | None, key: str) -> str | None:
    if v is None:
        return None
    return f"{v:+.3f}" if key == "changed_iou" else f"{100 * v:+.2f}%"


def _domain_key(domain: str) -> str:
    d = str(domain).lower().replace("_", "-").replace(" ", "-")
    return _DOMAIN_ALIASES.get(d, _DOMAIN_ALIASES.get(d.split("-")[0], d))


def _cross(records: list[dict[str, Any]]) -> Table:
    rows = []
    for r in records:
        key = _domain_key(r.get("domain", "unknown"))
        p = PAPER_CROSS_DOMAIN.get(key, (str(r.get("domain")), None, None, None, None, None))
        rows.append([p[0], r.get("model"), r.get("train_n"), p[1], r.get("split_n"), p[2],
                     r.get("terrain_mae_m"), p[3], r.get("changed_iou"), p[4], r.get("volume_mae_m3"), p[5],
                     r.get("no_change_terrain_mae_m"), r.get("mean_volume_mae_m3")])
    return Table("Domain-specific evaluation",
                 ["Domain", "Model", "Train N", "paper", "Test N", "paper", "Terrain MAE (m)", "paper",
                  "IoU", "paper", "Volume MAE (m^3)", "paper", "no-change terrain MAE (m)",
                  "mean-volume MAE (m^3)"], rows,
                 [f"ours: {_splits(records)} split, one row per run/store",
                  "baselines on the same split, no model: no-change predicts delta_h = 0 (IoU 0); "
                  "mean-volume predicts the train split's mean load for every scoop"])


def _splits(records: list[dict[str, Any]]) -> str:
    return "/".join(sorted({str(r.get("split")) for r in records}))


def build_table(kind: str, records: list[dict[str, Any]]) -> list[Table]:
    """The table(s) of ``kind`` from metrics records (see :func:`load_run_metrics`)."""
    if kind not in KINDS:
        raise InputError(f"unknown table kind {kind!r}: expected one of {', '.join(KINDS)}")
    if not records:
        raise InputError(f"{kind} table: no runs given")
    if kind == "arch":
        return [_arch(records)]
    if kind == "spatial":
        return [_spatial(records)]
    if kind == "inputs":
        return list(_inputs(records))
    return [_cross(records)]


def _bar_chart(kind: str, records: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if kind == "inputs":
        by = {r["inputs"]: r for r in records}
        labels = [k for k in INPUT_ORDER if k in by] + sorted(set(by) - set(INPUT_ORDER))
        recs = [by[k] for k in labels]
    else:
        recs = sorted(records, key=lambda r: int(r["roi_cells"]))
        labels = [PAPER_SPATIAL.get(int(r["roi_cells"]), (f"R={r['roi_cells']}",))[0] for r in recs]
    panels = [("terrain_mae_m", "(a) Terrain MAE (mm)", 1e3),
              ("changed_mae_m", "(b) Changed-region MAE (mm)", 1e3),
              ("changed_iou", "(c) IoU", 1.0), ("volume_mae_m3", "(d) Loaded-volume MAE (m$^3$)", 1.0)]
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.2))
    for ax, (key, title, scale) in zip(axes, panels, strict=True):
        vals = [float("nan") if _missing(r.get(key)) else float(r[key]) * scale for r in recs]
        bars = ax.bar(labels, vals, color="#4C72B0")
        ax.bar_label(bars, fmt="%.3g", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.tick_params(axis="x", labelsize=9)
    fig.suptitle("Input ablation" if kind == "inputs" else "Spatial-support ablation", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_table(kind: str, runs: Sequence[str | os.PathLike], out_dir: str | os.PathLike, *,
                split: str | None = None) -> dict[str, Path]:
    """Render the ``kind`` table of ``runs`` into ``out_dir``: ``<kind>.md``, ``<kind>.csv`` (and
    ``<kind>_changes.csv``, ``<kind>.png`` for the ablations). Returns the written paths by role."""
    prefer = ("test", "val") if kind == "cross-domain" else ("val", "test")
    records = [load_run_metrics(r, split=split, prefer=prefer) for r in runs]
    tables = build_table(kind, records)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = kind.replace("-", "_")
    paths = {"markdown": out / f"{stem}.md", "csv": out / f"{stem}.csv"}
    paths["markdown"].write_text("\n".join(t.markdown() for t in tables))
    tables[0].write_csv(paths["csv"])
    if len(tables) > 1:
        paths["changes_csv"] = out / f"{stem}_changes.csv"
        tables[1].write_csv(paths["changes_csv"])
    if kind in ("inputs", "spatial"):
        paths["png"] = out / f"{stem}.png"
        _bar_chart(kind, records, paths["png"])
    return paths
