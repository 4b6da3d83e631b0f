"""A sample store as a Hugging Face ``datasets`` folder (parquet shards per split + a dataset card), and back.

Layout of the folder::

    README.md                        dataset card: YAML header (licence, configs), schema table with
                                     units, splits, provenance, normalization stats, how to load
    data/<split>-NNNNN-of-MMMMM.parquet
                                     one row per sample (scoop): a column per schema array (ROI arrays
                                     as nested fixed-size lists, ``[x][y]``), plus ``sample_index``, the
                                     sample's position in the store
    episodes/episodes.parquet        the episode table (id, first_sample, n_samples, split, context)
    wam_store.json                   the store's root attributes and array specs, for :func:`import_hf`

``datasets.load_dataset(DIR)`` reads the default config (the samples, one split per store split) and
``datasets.load_dataset(DIR, "episodes")`` the episode table. :func:`push_hf` uploads the folder to the
Hub with ``huggingface_hub`` when a token is available.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path

import numpy as np

from wam.errors import InputError
from wam.interop.rebuild import rebuild_store
from wam.schemas.sample import ARRAYS, SPLIT_NAMES
from wam.schemas.store import SampleStore

__all__ = ["export_hf", "hub_token", "import_hf", "push_hf"]

META_FILE = "wam_store.json"
EPISODES_FILE = "episodes/episodes.parquet"
SHARD_BYTES = 256 << 20  # uncompressed bytes of samples per parquet shard (the Hub suggests < 500 MB)


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise InputError("the Hugging Face export needs pyarrow: pip install 'wam[hf]'") from None
    return pa, pq


def _column(pa, values: np.ndarray):
    """A numpy block ``[n, *rest]`` as an arrow column of nested fixed-size lists (a scalar column if 1-D)."""
    arr = pa.array(np.ascontiguousarray(values).reshape(-1))
    for size in reversed(values.shape[1:]):
        arr = pa.FixedSizeListArray.from_arrays(arr, size)
    return arr


def _numpy(column, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """An arrow column of nested fixed-size lists back to numpy ``[n, *shape]``."""
    arr = column.combine_chunks() if hasattr(column, "combine_chunks") else column
    for _ in shape:
        arr = arr.flatten()
    return np.asarray(arr.to_numpy(zero_copy_only=False), dtype=dtype).reshape(-1, *shape)


def export_hf(
    store: SampleStore,
    out_dir: str | os.PathLike,
    *,
    licence: str | None = None,
    shard_bytes: int = SHARD_BYTES,
    overwrite: bool = False,
) -> Path:
    """Write ``store`` as a ``datasets``-loadable folder ``out_dir`` (built aside, then renamed into place).

    Args:
        store: The store to export (its committed samples).
        out_dir: The folder to create.
        licence: The card's licence (a Hub licence id such as ``cc-by-4.0``); default the store
            provenance's ``licence``/``license``, else ``unknown``.
        shard_bytes: Uncompressed sample bytes per parquet shard.
        overwrite: Replace an existing ``out_dir``.
    """
    pa, pq = _pyarrow()
    out = Path(out_dir)
    if out.exists() and not overwrite:
        raise InputError(f"{out}: already exists (pass overwrite to replace it)")
    licence = licence or store.provenance.get("licence") or store.provenance.get("license") or "unknown"
    tmp = out.parent / f".{out.name}.writing-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    (tmp / "data").mkdir(parents=True)
    try:
        row_bytes = sum(int(np.prod(store.array(n).shape[1:], dtype=np.int64)) * spec.dtype.itemsize
                        for n, spec in ARRAYS.items())
        rows_per_shard = max(1, int(shard_bytes) // max(1, row_bytes))
        splits = {}
        for code, name in enumerate(SPLIT_NAMES):
            idx = store.split_indices(code)
            if idx.size == 0:
                continue
            n_shards = -(-idx.size // rows_per_shard)
            for s in range(n_shards):
                rows = idx[s * rows_per_shard : (s + 1) * rows_per_shard]
                table = pa.table({"sample_index": pa.array(rows.astype(np.int64)),
                                  **{n: _column(pa, store.read(n, rows)) for n in ARRAYS}})
                pq.write_table(table, tmp / "data" / f"{name}-{s:05d}-of-{n_shards:05d}.parquet",
                               compression="zstd")
            splits[name] = {"samples": int(idx.size), "shards": n_shards}
        episodes = store.episodes_table()
        (tmp / "episodes").mkdir()
        pq.write_table(pa.table({k: pa.array([str(v) for v in c] if c.dtype.kind in "TUO" else c)
                                 for k, c in episodes.items()}), tmp / EPISODES_FILE, compression="zstd")
        meta = {
            "format": "wam-hf",
            "attrs": store.attrs,
            "arrays": {n: {"dtype": s.dtype.str, "dims": list(s.dims),
                           "shape": list(store.array(n).shape[1:]), "units": s.units,
                           "description": s.description} for n, s in ARRAYS.items()},
            "splits": splits,
        }
        (tmp / META_FILE).write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
        (tmp / "README.md").write_text(_card(store, meta, episodes, licence))
        if out.exists():
            shutil.rmtree(out)
        os.rename(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.4g}" if isinstance(value, float) else str(value)


def _card(store: SampleStore, meta: dict, episodes: dict, licence: str) -> str:
    """The dataset card: a YAML header the Hub reads, then what the data are and how to use them."""
    name = store.path.name
    configs = ["configs:", "- config_name: default", "  data_files:"]
    for split in meta["splits"]:
        configs += [f"  - split: {split}", f"    path: data/{split}-*.parquet"]
    configs += ["- config_name: episodes", f"  data_files: {EPISODES_FILE}"]
    lines = ["---", f"license: {licence}", f"pretty_name: wam {store.domain} scoops ({name})",
             "task_categories:", "- robotics", "tags:", "- wam", "- excavation", "- wheel-loader",
             "- world-model", *configs, "---", "",
             f"# wam {store.domain} scoop dataset: {name}", "",
             f"One row per scoop of a wheel-loader bucket: the pre-scoop terrain in a "
             f"{store.roi_cells} x {store.roi_cells} region of interest at {store.resolution_m} m "
             f"({store.roi_size_m} m side) in the ROI frame (x along the approach heading), the scoop's "
             f"sweep and dig depth, the terrain change and the loaded volume. Written by "
             f"`wam export --format hf` from a wam sample store (schema "
             f"{store.attrs.get('schema_version')}); `wam import hf` rebuilds the store, arrays identical.",
             "", "## Splits (group-disjoint by episode)", "", "| split | samples | episodes |",
             "| --- | --- | --- |"]
    for code, split in enumerate(SPLIT_NAMES):
        n_ep = int((episodes["split"] == code).sum())
        lines.append(f"| {split} | {meta['splits'].get(split, {}).get('samples', 0)} | {n_ep} |")
    lines += ["", "## Columns", "", "| column | dtype | shape per sample | units | description |",
              "| --- | --- | --- | --- | --- |",
              "| sample_index | int64 | scalar | 1 | position of the sample in the source store |"]
    for n, a in meta["arrays"].items():
        shape = " x ".join(f"{d}={s}" for d, s in zip(a["dims"][1:], a["shape"], strict=True)) or "scalar"
        lines.append(f"| {n} | {np.dtype(a['dtype']).name} | {shape} | {a['units']} | {a['description']} |")
    norm = store.norm
    lines += ["", "## Statistics (train split)", "",
              f"Training samples: {norm.get('n_train_samples')}; delta_h scale s_H (p99 |delta_h|): "
              f"{_fmt(norm.get('s_H'))} m; volume scale s_V: {_fmt(norm.get('s_V'))} m^3 "
              f"({norm.get('s_V_source')}); bucket capacity: {_fmt(store.bucket_capacity_m3)} m^3; "
              f"changed-region threshold tau_H: {_fmt(store.tau_h_m)} m.", "",
              "| channel | mean | std |", "| --- | --- | --- |"]
    stats = zip(norm.get("channels") or [], norm.get("mean") or [], norm.get("std") or [], strict=False)
    for c, m, s in stats:
        lines.append(f"| {c} | {_fmt(m)} | {_fmt(s)} |")
    provenance = json.dumps(store.provenance, indent=1, sort_keys=True)
    lines += ["", "## Provenance", "", "```json", provenance, "```",
              "", "## Licence", "", f"{licence}.", "", "## Loading", "", "```python",
              "import numpy as np, datasets",
              "ds = datasets.load_dataset(\"<this folder or repo>\", split=\"train\").with_format(\"numpy\")",
              "height = np.asarray(ds[0][\"height\"])  # [x, y] metres, NaN where invalid",
              "episodes = datasets.load_dataset(\"<this folder or repo>\", \"episodes\", split=\"train\")",
              "```", "", "Back to a wam store: `wam import hf <folder> --out STORE`.", ""]
    return "\n".join(lines)


def import_hf(src_dir: str | os.PathLike, out: str | os.PathLike) -> SampleStore:
    """Rebuild a sample store at ``out`` from a folder written by :func:`export_hf`."""
    pa, pq = _pyarrow()
    src = Path(src_dir)
    meta_path = src / META_FILE
    if not meta_path.is_file():
        raise InputError(f"{src}: not a wam Hugging Face export ({META_FILE} missing)")
    try:
        meta = json.loads(meta_path.read_text())
        attrs, specs = meta["attrs"], meta["arrays"]
        episodes = pq.read_table(src / EPISODES_FILE)
        shards = sorted((src / "data").glob("*.parquet"))
        tables = [pq.read_table(p) for p in shards]
    except (OSError, KeyError, json.JSONDecodeError, pa.ArrowException) as err:
        raise InputError(f"{src}: cannot read the export ({type(err).__name__}: {err})") from None
    n = int(attrs["committed"]["n_samples"])
    got = sum(t.num_rows for t in tables)
    if got != n:
        raise InputError(f"{src}: the parquet shards hold {got} samples, {META_FILE} says {n}")
    order = np.argsort(np.concatenate([t["sample_index"].to_numpy() for t in tables]) if tables
                       else np.zeros(0, np.int64), kind="stable")
    arrays = {}
    for name in ARRAYS:
        spec = specs[name]
        block = [_numpy(t[name], tuple(spec["shape"]), np.dtype(spec["dtype"])) for t in tables]
        arrays[name] = np.concatenate(block)[order] if block else np.zeros((0, *spec["shape"]))
    table = {c: episodes[c].to_numpy(zero_copy_only=False) for c in episodes.column_names}

    def read(name: str, a: int, b: int) -> np.ndarray:
        return arrays[name][a:b]

    return rebuild_store(out, attrs=attrs, table=table, read=read, source=str(src))


def hub_token(repo_id: str, *, token: str | None = None) -> str:
    """The Hub token for pushing to ``repo_id``: ``token``, ``HF_TOKEN`` or the saved login, else an error."""
    try:
        import huggingface_hub
    except ImportError:
        raise InputError("pushing to the Hub needs huggingface_hub: pip install 'wam[hf]'") from None
    token = token or os.environ.get("HF_TOKEN") or huggingface_hub.get_token()
    if not token:
        raise InputError(f"cannot push to {repo_id}: no Hugging Face token "
                         "(set HF_TOKEN or run `huggingface-cli login`)")
    return token


def push_hf(
    out_dir: str | os.PathLike, repo_id: str, *, token: str | None = None, private: bool = False
) -> str:
    """Upload an exported folder to the Hub dataset repository ``repo_id``; returns its URL.

    The token is ``token``, else ``HF_TOKEN``, else the one ``huggingface-cli login`` saved; without one
    this raises before contacting the Hub.
    """
    token = hub_token(repo_id, token=token)
    import huggingface_hub

    api = huggingface_hub.HfApi(token=token)
    try:
        api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
        api.upload_folder(folder_path=str(out_dir), repo_id=repo_id, repo_type="dataset")
    except Exception as err:  # network and Hub errors have many types; report them as one line
        raise InputError(f"cannot push {out_dir} to {repo_id}: {type(err).__name__}: {err}") from None
    return f"https://huggingface.co/datasets/{repo_id}"
