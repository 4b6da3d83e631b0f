"""Every kind of corruption the validator knows, made on a tiny real store: each is caught, in one line.

The table in docs/store.md is this run's result (kind, caught, message); a test checks it lists every
kind of :data:`wam.schemas.validate.KINDS` with the message of this run. Regenerate it with
``WAM_UPDATE_CORRUPTION_TABLE=1 python3 -m pytest tests/schemas/test_corruption.py``.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from wam.schemas.sample import ARRAYS
from wam.schemas.store import SampleStore, StoreWriter
from wam.schemas.store.attributes import decode_attrs, encode_attrs, load_accumulator, write_accumulator
from wam.schemas.synthetic import write_synthetic_store
from wam.schemas.validate import KINDS, validate_store

R = 16
CHUNK = 8  # 24 samples in three chunks
DOCS = Path(__file__).resolve().parents[2] / "docs" / "store.md"
TABLE_START, TABLE_END = "<!-- corruption table: start -->", "<!-- corruption table: end -->"


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    path = tmp_path_factory.mktemp("corrupt") / "template.zarr"
    write_synthetic_store(path, n_episodes=6, n=4, roi_cells=R, chunk_samples=CHUNK)
    return path


def _array(p, name):
    return zarr.open_array(store=zarr.storage.LocalStore(p), path=name, mode="r+")


def _root(p, edit):
    meta = json.loads((p / "zarr.json").read_text())
    edit(meta)
    (p / "zarr.json").write_text(json.dumps(meta))


def _attrs(p, edit):
    """Edit the root attributes as wam reads them (nested), stored back flat."""

    def nested(m):
        a = decode_attrs(m["attributes"])
        edit(a)
        m["attributes"] = encode_attrs(a)

    _root(p, nested)


def _stale_accumulator(p):
    """A well-formed accumulator, named by the root, that is not the train split's."""
    raw = json.loads((p / "zarr.json").read_text())["attributes"]
    acc = load_accumulator(p, raw)
    acc["mean"][0] += 0.05
    digest = write_accumulator(p, acc, None, durable=False)
    _attrs(p, lambda a: a.update(norm_accumulator_digest=digest))


def _own_and_consolidated(p, name, edit):
    meta = json.loads((p / name / "zarr.json").read_text())
    edit(meta)
    (p / name / "zarr.json").write_text(json.dumps(meta))
    _root(p, lambda m: edit(m["consolidated_metadata"]["metadata"][name]))


def _replace(p, name, data, chunks=None):
    """Recreate an array with other data, dtype or chunks and zarr's default codecs (a foreign writer)."""
    dims = _array(p, name).metadata.dimension_names
    shutil.rmtree(p / name)
    arr = zarr.create_array(
        store=zarr.storage.LocalStore(p),
        name=name,
        shape=data.shape,
        dtype=data.dtype,
        chunks=chunks or data.shape,
        dimension_names=dims,
    )
    arr[...] = data


def _read(p, name):
    return np.asarray(_array(p, name)[...])


def _valid_cell(p, sample):
    on = np.argwhere(_read(p, "valid")[sample] == 1)
    i, j = on[len(on) // 2]
    return int(i), int(j)


def _set(name, index, value):
    def make(p):
        _array(p, name)[index] = value

    return make


def _on_valid(name, value, sample=13, component=None):
    def make(p):
        i, j = _valid_cell(p, sample)
        idx = (sample, i, j) if component is None else (sample, component, i, j)
        _array(p, name)[idx] = value

    return make


def _scale_normal(factor):
    def make(p):
        i, j = _valid_cell(p, 9)
        arr = _array(p, "normals")
        arr[9, :, i, j] = np.asarray(arr[9, :, i, j]) * factor

    return make


def _dig_outside_sweep(p):
    i, j = np.argwhere(_read(p, "sweep")[2] == 0)[0]
    _array(p, "dig_depth")[2, int(i), int(j)] = 0.3


def _flip_byte(p):
    chunk = p / "height" / "c" / "1" / "0" / "0"
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x10
    chunk.write_bytes(bytes(data))


def _copy_train_episode_into_test(p):
    s = SampleStore.open(p)
    t = s.episodes_table()
    e = int(np.flatnonzero(t["split"] == 0)[0])
    a, k = int(t["first_sample"][e]), int(t["n_samples"][e])
    samples = {name: s.read(name, slice(a, a + k)) for name in ARRAYS}
    for name in ("split", "digest", "episode"):
        samples.pop(name)
    context = {"geometry_id": "copy", "material": {"friction_deg": 1.0}}
    with StoreWriter.resume(p) as w:
        w.append_episode(99, samples, context=context, split="test")


def _bump_committed(p):
    _attrs(p, lambda a: a["committed"].update(n_samples=a["committed"]["n_samples"] + 4))


def _extra_array(p):
    zarr.create_array(store=zarr.storage.LocalStore(p), name="extra", shape=(24,), dtype="float32")


def _nudge_height(p):
    i, j = _valid_cell(p, 20)
    arr = _array(p, "height")
    arr[20, i, j] = float(arr[20, i, j]) + 0.01


# kind -> how a user (or a disk) makes it
CORRUPTIONS = {
    "store_missing": lambda p: shutil.rmtree(p),
    "zarr_json_invalid": lambda p: (p / "zarr.json").write_text('{"zarr_format": 3, "node_ty'),
    "attrs_missing": lambda p: _attrs(p, lambda a: a.pop("provenance")),
    "schema_version_old": lambda p: _attrs(p, lambda a: a.update(schema_version="1.0")),
    "schema_version_unknown": lambda p: _attrs(p, lambda a: a.update(schema_version="0.1")),
    "domain_invalid": lambda p: _attrs(p, lambda a: a.update(domain="")),
    "committed_invalid": lambda p: _attrs(p, lambda a: a["committed"].update(n_samples="24")),
    "resplit_interrupted": lambda p: _attrs(p, lambda a: a.update(resplit_in_progress=True)),
    "array_missing": lambda p: shutil.rmtree(p / "volume"),
    "array_metadata_invalid": lambda p: (p / "height" / "zarr.json").unlink(),
    "array_wrong_shape": lambda p: _replace(p, "height", np.zeros((24, R, R + 1), np.float32)),
    "array_wrong_dtype": lambda p: _replace(p, "sweep", _read(p, "sweep").astype(np.float32), (CHUNK, R, R)),
    "array_wrong_dims": lambda p: _own_and_consolidated(
        p, "valid", lambda m: m.update(dimension_names=["sample", "row", "col"])
    ),
    "array_wrong_chunks": lambda p: _own_and_consolidated(
        p, "dig_depth", lambda m: m["chunk_grid"]["configuration"].update(chunk_shape=[CHUNK, R, R // 2])
    ),
    "array_no_checksum": lambda p: _replace(p, "remaining_ratio", _read(p, "remaining_ratio"), (CHUNK,)),
    "consolidated_stale": lambda p: _root(
        p, lambda m: m["consolidated_metadata"]["metadata"]["height"].update(shape=[20, R, R])
    ),
    "consolidated_mismatch": lambda p: _root(
        p, lambda m: m["consolidated_metadata"]["metadata"]["volume"].update(data_type="float64")
    ),
    "chunks_inconsistent": lambda p: _replace(p, "step", _read(p, "step"), (4,)),
    "unknown_array": _extra_array,
    "coordinate_invalid": _set("x", 0, 5.0),
    "chunk_missing": lambda p: (p / "action" / "c" / "1" / "0").unlink(),
    "chunk_corrupt": _flip_byte,
    "committed_inconsistent": _bump_committed,
    "episodes_table_invalid": _set("episodes/first_sample", 2, 9),
    "split_invalid": _set("split", 5, 7),
    "split_leakage": lambda p: _set("split", 1, (int(_read(p, "split")[0]) + 1) % 3)(p),
    "duplicate_across_splits": _copy_train_episode_into_test,
    "digest_mismatch": _nudge_height,
    "valid_not_binary": _set("valid", (5, 0, 0), 2),
    "sweep_not_binary": _set("sweep", (5, 0, 0), 2),
    "volume_valid_not_binary": _set("volume_valid", 5, 2),
    "height_not_finite": _on_valid("height", np.nan),
    "delta_h_not_finite": _on_valid("delta_h", np.inf),
    "delta_h_implausible": _on_valid("delta_h", -965.0),
    "normals_not_finite": _on_valid("normals", np.nan, component=0),
    "normals_not_unit": _scale_normal(1.1),
    "normals_not_up": _scale_normal(-1.0),
    "dig_depth_not_finite": _set("dig_depth", (7, 3, 3), np.nan),
    "dig_depth_negative": _set("dig_depth", (7, 3, 3), -0.1),
    "dig_depth_outside_sweep": _dig_outside_sweep,
    "volume_not_finite": _set("volume", 3, np.nan),
    "volume_negative": lambda p: (_set("volume", 3, -1.0)(p), _set("volume_valid", 3, 1)(p)),
    "volume_above_capacity": lambda p: (_set("volume", 3, 9.5)(p), _set("volume_valid", 3, 1)(p)),
    "volume_without_label": lambda p: (_set("volume_valid", 4, 0)(p), _set("volume", 4, 1.0)(p)),
    "action_out_of_range": _set("action", (6, 2), 1.7),
    "remaining_ratio_out_of_range": _set("remaining_ratio", 6, 2.0),
    "roi_pose_not_finite": _set("roi_pose", (6, 1), np.inf),
    "step_negative": _set("step", 6, -1),
    "norm_stale": lambda p: _attrs(p, lambda a: a["norm"]["mean"].__setitem__(0, a["norm"]["mean"][0] + 0.5)),
    "norm_accumulator_stale": _stale_accumulator,
    "norm_invalid": lambda p: _attrs(p, lambda a: a["norm"]["std"].__setitem__(1, -1.0)),
}


def _run(template, tmp_path, kind):
    p = tmp_path / kind / "s.zarr"
    shutil.copytree(template, p)
    CORRUPTIONS[kind](p)
    return p, validate_store(p)


def _message(p, v) -> str:
    return str(v).replace(str(p), "STORE")


def test_every_kind_has_a_corruption():
    assert sorted(CORRUPTIONS) == sorted(KINDS)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_each_corruption_is_caught_in_one_line(template, tmp_path, kind):
    _, found = _run(template, tmp_path, kind)
    assert kind in {v.kind for v in found}, [str(v) for v in found]
    for v in found:
        assert "\n" not in str(v) and len(str(v)) < 400, str(v)


def test_flipped_byte_names_array_chunk_and_samples(template, tmp_path):
    p, found = _run(template, tmp_path, "chunk_corrupt")
    [v] = [v for v in found if v.kind == "chunk_corrupt"]
    assert "'height'" in v.message and "chunk 1" in v.message and "samples 8-15" in v.message
    with pytest.raises(Exception) as err:
        SampleStore.open(p).read("height", slice(0, 24))
    assert type(err.value).__name__ == "StoreError" and "chunk 1 (samples 8-15)" in str(err.value)


def test_deleted_chunk_is_not_read_as_fill_values(template, tmp_path):
    p, _ = _run(template, tmp_path, "chunk_missing")
    s = SampleStore.open(p)
    s.read("action", slice(0, 8))  # chunk 0 is there
    with pytest.raises(Exception, match=r"'action': chunk 1 \(samples 8-15\) is missing"):
        s.read("action", [3, 12])


def _table(template, tmp_path) -> str:
    rows = ["| kind | caught | message (this test's store) |", "| --- | --- | --- |"]
    for kind in KINDS:
        p, found = _run(template, tmp_path, kind)
        hit = [v for v in found if v.kind == kind]
        message = _message(p, hit[0]).replace("|", "\\|") if hit else "-"
        rows.append(f"| `{kind}` | {'yes' if hit else 'no'} | {message} |")
    return "\n".join(rows)


def test_docs_table_matches_this_run(template, tmp_path):
    table = _table(template, tmp_path)
    text = DOCS.read_text()
    start, end = text.index(TABLE_START) + len(TABLE_START), text.index(TABLE_END)
    if os.environ.get("WAM_UPDATE_CORRUPTION_TABLE"):
        text = text[:start] + "\n" + table + "\n" + text[end:]
        DOCS.write_text(text)
        end = text.index(TABLE_END)
    assert text[start:end].strip() == table, "docs/store.md's corruption table is out of date (module doc)"


def test_random_single_bit_flips_are_all_caught(template, tmp_path):
    """30 single-bit flips, each in a random chunk of a random array: each is named, none a traceback."""
    rng = np.random.default_rng(19)
    files = sorted(f for f in template.rglob("*") if f.is_file() and "/c/" in f.as_posix())
    assert len(files) > 40
    for k in range(30):
        p = tmp_path / f"flip{k}" / "s.zarr"
        shutil.copytree(template, p)
        target = p / files[int(rng.integers(len(files)))].relative_to(template)
        data = bytearray(target.read_bytes())
        bit = int(rng.integers(8 * len(data)))
        data[bit // 8] ^= 1 << (bit % 8)
        target.write_bytes(bytes(data))
        found = validate_store(p)
        name = target.relative_to(p).as_posix().split("/c/")[0]
        hit = [v for v in found if v.kind == "chunk_corrupt" and f"'{name}'" in v.message]
        assert hit, (target, [str(v) for v in found])
        shutil.rmtree(p.parent)


def test_a_store_path_with_a_colon_keeps_the_whole_message(template, tmp_path):
    """The validator strips the store's own path from a read error, not the text up to the first ': '."""
    p = tmp_path / "site: north" / "s.zarr"
    shutil.copytree(template, p)
    CORRUPTIONS["chunk_corrupt"](p)
    [v] = [v for v in validate_store(p) if v.kind == "chunk_corrupt"]
    assert v.message.startswith("array 'height'") and "north" not in v.message, v.message
