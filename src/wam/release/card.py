"""The model and data cards (``README.md``) of released artefacts, written from the files of a run or store.

Every figure on a card is read from a file: the parameter count from the weights' safetensors header,
the data's provenance and split sizes from the store's attributes, the metrics from the run's
``metrics_<split>.json`` (``wam evaluate``) or, without them, its best epoch in ``history.csv``, the
licence from the installed wam package's metadata.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from importlib import metadata
from typing import Any

__all__ = ["package_licence", "parameter_count", "proposal_card", "store_card", "world_model_card"]

# (metrics key, column header) of the world-model metrics table; units in the headers.
_METRICS = (("split_n", "samples"), ("terrain_mae_m", "terrain MAE (m)"),
            ("changed_mae_m", "changed-cell MAE (m)"), ("changed_iou", "changed IoU"),
            ("volume_mae_m3", "volume MAE (m³)"))


def package_licence() -> str:
    """The licence of the installed wam package (``pyproject.toml``'s ``license``), or ``unknown``."""
    try:
        meta = metadata.metadata("wam")
    except metadata.PackageNotFoundError:
        return "unknown"
    return meta.get("License-Expression") or meta.get("License") or "unknown"


def parameter_count(weights: str | os.PathLike) -> int:
    """Number of scalars stored in a safetensors file (read from its header, no tensor is loaded)."""
    from safetensors import safe_open

    with safe_open(os.fspath(weights), framework="np") as f:
        total = 0
        for key in f.keys():
            n = 1
            for d in f.get_slice(key).get_shape():
                n *= int(d)
            total += n
    return total


def _fmt(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower() if isinstance(value, bool) else "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, int):
        return f"{value:,}"
    return str(value)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return lines


def _front_matter(licence: str, tags: Sequence[str]) -> list[str]:
    # Hugging Face Hub metadata, so the folder is a valid model repository as it is.
    return ["---", f"license: {licence.lower()}", "library_name: wam", "tags:", *[f"- {t}" for t in tags],
            "---", ""]


def _store_section(store: Any, *, label: str) -> list[str]:
    prov = dict(store.provenance or {})
    attrs = getattr(store, "attrs", {}) or {}
    rows = [("store", label), ("domain", store.domain), ("schema version", attrs.get("schema_version")),
            ("generator", prov.get("generator")), ("generator version", prov.get("generator_version")),
            ("wam version", prov.get("wam_version")), ("seed", prov.get("seed")),
            ("ROI", f"{store.roi_cells} x {store.roi_cells} cells of {store.resolution_m:g} m "
                    f"({store.roi_size_m:g} m)")]
    if prov.get("config"):
        rows.append(("generator config", json.dumps(prov["config"], sort_keys=True)))
    for key in ("imported_from", "subset_of"):
        if prov.get(key):
            rows.append((key.replace("_", " "), prov[key]))
    splits = store.split_summary()
    lines = [*_table(["", ""], rows), ""]
    lines += _table(["split", "samples", "episodes"],
                    [(s, splits.get(s, {}).get("samples", 0), splits.get(s, {}).get("groups", 0))
                     for s in ("train", "val", "test")])
    return lines


def _licence_section(licence: str) -> list[str]:
    return ["## Licence", "",
            f"{licence}, the licence of the wam package that trained it and generated its data.", ""]


def world_model_card(name: str, *, run: Mapping[str, Any], parameters: int, store: Any, store_label: str,
                     metrics: Mapping[str, Mapping[str, Any]], best: Mapping[str, Any] | None,
                     licence: str) -> str:
    """The card of a world-model run: ``run`` is its ``config.json``, ``metrics`` its
    ``{split: metrics_<split>.json}``, ``best`` its best epoch's ``history.csv`` row."""
    cfg = dict(run.get("config", {}))
    options = dict(cfg.get("extra", {}).get("model_options", {}))
    lines = _front_matter(licence, ["world-model", "excavation", "wheel-loader", str(store.domain)])
    lines += [f"# {name}", "",
              f"A wam world model: `{cfg.get('model')}` predicts the terrain change delta_h (m) of one "
              f"scoop over a {store.roi_cells} x {store.roi_cells} ROI and the loaded volume (m³), from the "
              f"pre-scoop heights and the scoop's action maps (inputs {cfg.get('inputs')}).", "",
              "## Architecture", ""]
    shown = json.dumps(options, sort_keys=True) if options else "default"
    lines += _table(["", ""], [("model", cfg.get("model")), ("parameters", parameters),
                               ("inputs", cfg.get("inputs")), ("ROI cells", cfg.get("roi_cells")),
                               ("model options", shown)])
    lines += ["", "## Training data", "", *_store_section(store, label=store_label)]
    lines += ["", "## Training", ""]
    settings = [(k, cfg.get(k)) for k in ("epochs", "batch_size", "lr", "weight_decay", "lambda_v", "seed",
                                          "device")]
    lines += _table(["", ""], [*settings, ("status", run.get("status")), ("epochs run", run.get("epoch")),
                               ("best epoch", run.get("best_epoch")),
                               ("best validation loss", run.get("best_val_loss"))])
    lines += ["", "## Metrics", ""]
    if metrics:
        lines += ["From `wam evaluate` (`metrics_<split>.json` in this folder):", ""]
        lines += _table(["split", *[h for _, h in _METRICS], "device"],
                        [(s, *[m.get(k) for k, _ in _METRICS], m.get("device")) for s, m in metrics.items()])
    elif best:
        lines += ["The run was not evaluated with `wam evaluate`; its best epoch's validation metrics "
                  "(`history.csv`):", ""]
        lines += _table([h for _, h in _METRICS[1:]], [[best.get(f"val_{k}") for k, _ in _METRICS[1:]]])
    else:
        lines += ["The run folder holds no metrics."]
    lines += ["", *_licence_section(licence), "## Use", "", "```bash",
              f"wam fetch {name}                      # prints the cached folder",
              f"wam evaluate \"$(wam fetch {name})\" --data STORE --split test --out metrics.json",
              f"wam plan evaluate --world-model {name} --proposal PROPOSAL --out table5",
              "```", "", "```python", "import wam", "",
              f"model = wam.WorldModel.load(\"{name}\")  # fetched, or from $WAM_ARTEFACTS_URL",
              "delta_h_m, volume_m3 = model.predict(inputs)  # height, normals, sweep, dig_depth, valid",
              "```", ""]
    return "\n".join(lines)


def proposal_card(name: str, *, payload: Mapping[str, Any], parameters: int, licence: str) -> str:
    """The card of a proposal-model run (the conditional DDPM): ``payload`` is its ``proposal.json``."""
    cfg = dict(payload.get("config", {}))
    meta = dict(payload.get("meta", {}))
    lines = _front_matter(licence, ["diffusion", "ddpm", "excavation", "wheel-loader", "minslope"])
    lines += [f"# {name}", "",
              "The wam proposal model: a conditional DDPM over the 7-D scoop action, conditioned on the "
              f"workspace heights ({cfg.get('cells')} x {cfg.get('cells')} cells), the remaining ratio rho_t "
              "and the fill g_t. The planner samples its candidate scoops from it.", "",
              "## Architecture", ""]
    lines += _table(["", ""], [("parameters", parameters), *sorted(cfg.items())])
    data = meta.get("data")
    lines += ["", "## Training data", ""]
    what = ("behaviour episodes simulated on the MinSlope training configurations (`--data simulate`)"
            if data == "simulate" else f"the store `{data}`")
    lines += _table(["", ""], [("data", what), ("transitions", meta.get("n_transitions")),
                               ("episodes", meta.get("n_episodes"))])
    lines += ["", "## Metrics", "", "Training loss (noise-prediction MSE, exponential moving average at the "
              "end of each stage):", ""]
    lines += _table(["stage", "steps", "final loss", "seconds"],
                    [(h.get("stage"), h.get("steps"), h.get("final_loss_ema"), h.get("seconds"))
                     for h in meta.get("history", [])])
    lines += ["", *_licence_section(licence), "## Use", "", "```bash",
              f"wam fetch {name}",
              f"wam plan evaluate --proposal {name} --world-model WORLD_MODEL --out table5", "```", "",
              "```python", "from wam.plan.diffusion import ProposalModel", "",
              f"proposal = ProposalModel.load(\"{name}\")  # fetched, or from $WAM_ARTEFACTS_URL", "```", ""]
    return "\n".join(lines)


def store_card(name: str, *, store: Any, source_label: str, samples: int, licence: str) -> str:
    """The card of a small sample store cut from a larger one."""
    lines = _front_matter(licence, ["excavation", "wheel-loader", str(store.domain)])
    lines += [f"# {name}", "",
              f"A small wam sample store: the first {samples} test-split samples of `{source_label}`, as a "
              "store of its own (zarr v3, the wam sample schema). Open it with `wam.SampleStore.open` or "
              "`xarray.open_zarr`; check it with `wam validate`.", "",
              "## Data", "", *_store_section(store, label=name)]
    lines += ["", *_licence_section(licence), "## Use", "", "```bash", f"wam fetch {name}",
              f"wam inspect \"$(wam fetch {name})\"", "```", "", "```python", "import wam", "",
              "from wam.release import fetch_artefact", "",
              f"store = wam.SampleStore.open(fetch_artefact(\"{name}\"))  # the source: $WAM_ARTEFACTS_URL",
              "heights_m = store.read(\"height\", slice(0, 8))", "```", ""]
    return "\n".join(lines)
