"""``wam release``: pack a trained run or a small sample store into a release folder, with its card.

Each call adds (or replaces) one artefact ``NAME`` in the release folder ``out``: the folder
``out/NAME/`` (the run's weights, config and metrics, or a store; and ``README.md``, the card) and its
entry in ``out/manifest.json`` (see :mod:`wam.release.manifest`). The artefact's folder is built in a
hidden sibling and renamed into place, then the manifest is rewritten atomically, so an interrupted
release leaves the previous state of that artefact (or, between the two renames, a manifest entry
whose digests the fetch refuses; releasing again repairs it).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import wam
from wam.errors import InputError, StoreError
from wam.release.card import package_licence, parameter_count, proposal_card, store_card, world_model_card
from wam.release.manifest import MANIFEST, check_name, file_records, manifest_text, parse_manifest
from wam.schemas.atomic_store import atomic_write_text

__all__ = ["CARD", "WORLD_MODEL_FILES", "release_proposal", "release_store", "release_world_model"]

CARD = "README.md"
# What a world-model artefact carries of its run folder (not the resume state nor the event files).
WORLD_MODEL_FILES = ("model.safetensors", "config.json", "norm.json", "history.csv", "metrics_val.json",
                     "metrics_test.json")
PROPOSAL_FILES = ("proposal.safetensors", "proposal.json")


def _store(path: str | os.PathLike, *, what: str):
    from wam.schemas.store import SampleStore

    try:
        return SampleStore.open(path)
    except (StoreError, InputError, OSError) as err:
        raise InputError(f"{what}: the store {path} cannot be opened ({err}); pass --data STORE "
                         "(the store it was trained on) so the card can name its data") from None


def _publish(out: str | os.PathLike, name: str, *, kind: str, summary: str,
             build: Callable[[Path], None]) -> dict[str, Any]:
    """Build artefact ``name`` with ``build(folder)``, move it into ``out`` and enter it in the manifest."""
    check_name(name)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / MANIFEST
    artefacts = parse_manifest(manifest.read_bytes(), source=str(manifest)) if manifest.is_file() else {}
    dest = out / name
    tmp = out / f".{name}.building-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    trash = out / f".{name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        tmp.mkdir()
        build(tmp)
        # Hidden files (a store's writer lock) are no part of the artefact.
        files = (p.relative_to(tmp) for p in sorted(tmp.rglob("*")) if p.is_file())
        names = [f.as_posix() for f in files if not any(part.startswith(".") for part in f.parts)]
        entry = {"kind": kind, "summary": summary, "wam_version": wam.__version__,
                 "files": file_records(tmp, names)}
        if dest.exists():
            os.rename(dest, trash)
        os.rename(tmp, dest)
        artefacts[name] = entry
        atomic_write_text(manifest, manifest_text(artefacts))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(trash, ignore_errors=True)
    return entry


def _best_epoch(run: Path, best: Any) -> dict[str, Any] | None:
    from wam.train.checkpoint import read_history

    rows = read_history(run)
    match = [r for r in rows if best is not None and r.get("epoch") == float(best)]
    return match[0] if match else (min(rows, key=lambda r: r.get("val_loss", np.inf)) if rows else None)


def release_world_model(run: str | os.PathLike, *, name: str, out: str | os.PathLike,
                        data: str | os.PathLike | None = None) -> dict[str, Any]:
    """Release a ``wam train`` run folder as artefact ``name`` in ``out``; returns its manifest entry.

    Args:
        run: The run folder (``model.safetensors``, ``config.json``, ``norm.json``).
        name: The artefact's name (``minslope-dignet-l``).
        out: The release folder.
        data: The store the run was trained on, when it is no longer at the path its config records.
    """
    from wam.train.checkpoint import check_run_folder

    run = check_run_folder(run)
    body = json.loads((run / "config.json").read_text())
    cfg = body.get("config", {})
    store_path = data if data is not None else cfg.get("data")
    if not store_path:
        raise InputError(f"{run}: its config names no store; pass --data STORE")
    store = _store(store_path, what=str(run))
    metrics = {}
    for split in ("val", "test"):
        path = run / f"metrics_{split}.json"
        if path.is_file():
            metrics[split] = json.loads(path.read_text())
    parameters = parameter_count(run / "model.safetensors")
    card = world_model_card(name, run=body, parameters=parameters, store=store,
                            store_label=Path(os.fspath(store_path)).name, metrics=metrics,
                            best=_best_epoch(run, body.get("best_epoch")), licence=package_licence())

    def build(folder: Path) -> None:
        for f in WORLD_MODEL_FILES:
            if (run / f).is_file():
                shutil.copyfile(run / f, folder / f)
        (folder / CARD).write_text(card)

    summary = (f"{cfg.get('model')} world model ({parameters:,} parameters, inputs {cfg.get('inputs')}) "
               f"trained on {store.domain} ({store.roi_cells} x {store.roi_cells} cells)")
    return _publish(out, name, kind="world-model", summary=summary, build=build)


def release_proposal(run: str | os.PathLike, *, name: str, out: str | os.PathLike) -> dict[str, Any]:
    """Release a ``wam plan train-proposal`` run folder (the DDPM) as artefact ``name`` in ``out``."""
    run = Path(run)
    missing = [f for f in PROPOSAL_FILES if not (run / f).is_file()]
    if missing:
        raise InputError(f"{run}: not a proposal-model run (no {', '.join(missing)})")
    try:
        payload = json.loads((run / "proposal.json").read_text())
    except ValueError as err:
        raise InputError(f"{run / 'proposal.json'}: not JSON ({err})") from None
    parameters = parameter_count(run / "proposal.safetensors")
    card = proposal_card(name, payload=payload, parameters=parameters, licence=package_licence())

    def build(folder: Path) -> None:
        for f in PROPOSAL_FILES:
            shutil.copyfile(run / f, folder / f)
        (folder / CARD).write_text(card)

    summary = f"proposal DDPM over the 7-D scoop action ({parameters:,} parameters)"
    return _publish(out, name, kind="proposal", summary=summary, build=build)


def release_store(store: str | os.PathLike, *, name: str, out: str | os.PathLike, samples: int = 64,
                  split: str = "test") -> dict[str, Any]:
    """Release the first ``samples`` samples of ``split`` of a store as a store of its own.

    Whole episodes are taken in store order, the last one cut to its first scoops, so every episode of
    the small store starts where its source episode starts. The small store is written by the ordinary
    writer (:func:`wam.interop.rebuild.rebuild_store`): it validates, and its norm is its own.
    """
    from wam.interop.rebuild import rebuild_store
    from wam.schemas.sample import SPLIT_NAMES

    if int(samples) < 1:
        raise InputError(f"--samples must be >= 1, got {samples}")
    source = _store(store, what=str(store))
    table = source.episodes_table()
    if split not in SPLIT_NAMES:
        raise InputError(f"split {split!r} is not one of {', '.join(SPLIT_NAMES)}")
    code = SPLIT_NAMES.index(split)
    picked, left = [], int(samples)
    for e in np.flatnonzero(np.asarray(table["split"]) == code):
        if left == 0:
            break
        n = min(int(table["n_samples"][e]), left)
        picked.append((int(e), n))
        left -= n
    if not picked:
        raise InputError(f"{store}: the {split} split is empty")
    taken = int(samples) - left
    rows = [e for e, _ in picked]
    small = {k: np.asarray(v)[rows] for k, v in table.items()}
    small["n_samples"] = np.array([n for _, n in picked], dtype=np.asarray(table["n_samples"]).dtype)
    attrs = dict(source.attrs)
    label = Path(os.fspath(store)).name
    attrs["provenance"] = {**dict(source.provenance or {}), "subset_of": f"{label}: the first {taken} "
                           f"{split}-split samples of {len(picked)} episode(s)"}

    def build(folder: Path) -> None:
        def read(array: str, a: int, b: int) -> np.ndarray:
            return source.read(array, slice(a, b))

        rebuilt = rebuild_store(folder / "store", attrs=attrs, table=small, read=read,
                                source=os.fspath(store))
        card = store_card(name, store=rebuilt, source_label=label, samples=taken, licence=package_licence())
        # The store is the artefact's folder itself, so SampleStore.open(fetch_artefact(NAME)) opens it.
        for item in (folder / "store").iterdir():
            os.rename(item, folder / item.name)
        (folder / "store").rmdir()
        (folder / CARD).write_text(card)

    summary = f"{taken} {split}-split samples of {label} ({source.domain}, {source.roi_cells} x " \
              f"{source.roi_cells} cells)"
    return _publish(out, name, kind="store", summary=summary, build=build)
