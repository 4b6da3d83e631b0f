"""wam release / wam fetch: a really trained run and a small store released, fetched from a file:// source
into a temporary cache, loaded by folder and by name, and the clear errors (damaged file, missing name,
no or unreachable source)."""

from __future__ import annotations

import hashlib
import json
import re

import numpy as np
import pytest
import torch

from wam.cli.main import main
from wam.release import (
    ENTRY,
    MANIFEST,
    ArtefactError,
    cache_root,
    fetch_artefact,
    read_manifest,
    release_proposal,
    release_store,
    release_world_model,
)
from wam.schemas.store import SampleStore
from wam.train.checkpoint import WorldModel
from wam.train.config import TrainConfig
from wam.train.evaluate import evaluate_run
from wam.train.trainer import train

INPUTS = ("height", "normals", "sweep", "dig_depth", "valid")


@pytest.fixture(autouse=True)
def isolated_cache(tmp_path, monkeypatch):
    """Every test fetches into its own cache and has no default source."""
    monkeypatch.setenv("WAM_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("WAM_ARTEFACTS_URL", raising=False)


@pytest.fixture(scope="module")
def released(module_store, tmp_path_factory):
    """A real two-epoch U-Net run on the tiny store, evaluated on its test split and released."""
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("release")
    cfg = TrainConfig(data=str(module_store.path), epochs=2, batch_size=8, model="unet", device="cpu",
                      extra={"model_options": {"widths": [8, 16]}})
    train(cfg, out=tmp / "run", log=None)
    evaluate_run(tmp / "run", split="test", device="cpu", latency=False)
    entry = release_world_model(tmp / "run", name="tiny-unet", out=tmp / "release")
    return tmp / "run", tmp / "release", entry


def _sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _inputs(store, n=4):
    idx = store.split_indices("test")[:n]
    return {k: store.read(k, idx) for k in INPUTS}


def test_the_release_lists_every_file_with_its_digest_and_a_card_from_the_run(released, module_store):
    run, release, entry = released
    manifest = json.loads((release / MANIFEST).read_text())
    assert manifest["format"] == "wam-release" and manifest["artefacts"]["tiny-unet"] == entry
    paths = {f["path"] for f in entry["files"]}
    assert paths == {"README.md", "model.safetensors", "config.json", "norm.json", "history.csv",
                     "metrics_test.json"}  # not the resume state, nor the event files
    for rec in entry["files"]:
        on_disk = release / "tiny-unet" / rec["path"]
        assert rec["bytes"] == on_disk.stat().st_size and rec["sha256"] == _sha256(on_disk)
    card = (release / "tiny-unet" / "README.md").read_text()
    wm = WorldModel.load(run)
    params = sum(t.numel() for t in wm.model.state_dict().values())
    assert f"| parameters | {params:,} |" in card
    assert "license: apache-2.0" in card and "Apache-2.0" in card
    assert f"| domain | {module_store.domain} |" in card
    splits = module_store.split_summary()
    for split in ("train", "val", "test"):
        row = f"| {split} | {splits[split]['samples']:,} | {splits[split]['groups']:,} |"
        assert row in card
    metrics = json.loads((run / "metrics_test.json").read_text())
    assert f"| test | {metrics['split_n']:,} | {metrics['terrain_mae_m']:.4g} |" in card


def test_a_fetched_run_loads_by_folder_and_by_name_and_predicts_like_it(released, module_store, tmp_path):
    run, release, _ = released
    folder = fetch_artefact("tiny-unet", source=release.as_uri())  # file://
    assert folder == cache_root() / "tiny-unet" and folder.is_relative_to(tmp_path / "cache")
    assert json.loads((folder / ENTRY).read_text())["source"] == release.as_uri()
    want = WorldModel.load(run).predict(_inputs(module_store))
    for source in (folder, "tiny-unet"):  # the cached folder, and the artefact's name
        got = WorldModel.load(source).predict(_inputs(module_store))
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    # A second fetch finds the cached copy intact and keeps it.
    stamp = (folder / "model.safetensors").stat().st_mtime_ns
    assert fetch_artefact("tiny-unet", source=str(release)) == folder
    assert (folder / "model.safetensors").stat().st_mtime_ns == stamp


def test_a_damaged_file_is_refused_and_the_cache_is_left_as_it_was(released, tmp_path):
    _, release, _ = released
    source = tmp_path / "published"
    import shutil

    shutil.copytree(release, source)
    good = fetch_artefact("tiny-unet", source=str(source))
    weights = source / "tiny-unet" / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(ArtefactError, match=r"tiny-unet: model\.safetensors from .* does not match the "
                                            r"manifest \(SHA-256"):
        fetch_artefact("tiny-unet", source=str(source), force=True)
    assert _sha256(good / "model.safetensors") == _sha256(release / "tiny-unet" / "model.safetensors")
    assert sorted(p.name for p in cache_root().iterdir()) == ["tiny-unet"]  # no half-fetched folder


def test_a_missing_name_or_source_is_one_clear_line(released, tmp_path, capsys):
    _, release, _ = released
    assert main(["fetch", "no-such-model", "--from", str(release)]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no-such-model: no such artefact" in err and "tiny-unet" in err
    assert main(["fetch", "tiny-unet"]) == 1  # no --from, no WAM_ARTEFACTS_URL
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no artefact source configured" in err and "WAM_ARTEFACTS_URL" in err
    assert main(["fetch", "tiny-unet", "--from", str(tmp_path / "nowhere")]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "manifest.json is missing" in err
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / MANIFEST).write_text('{"format": "wam-release", "artefacts": ')
    with pytest.raises(ArtefactError, match="the release manifest is not JSON"):
        fetch_artefact("tiny-unet", source=str(broken))
    with pytest.raises(ArtefactError, match=r"no-such-model: no such run folder.*wam fetch no-such-model"):
        WorldModel.load("no-such-model")
    assert not cache_root().exists() or not any(cache_root().iterdir())


def test_the_default_source_is_the_environment_variable(released, monkeypatch, module_store, capsys):
    _, release, _ = released
    monkeypatch.setenv("WAM_ARTEFACTS_URL", release.as_uri())
    assert main(["fetch", "--list"]) == 0
    assert re.match(r"tiny-unet\tworld-model\t[\d.]+ MB\tunet world model", capsys.readouterr().out)
    # Loading by name fetches from the default source when nothing is cached.
    dh, vol = WorldModel.load("tiny-unet").predict(_inputs(module_store, 2))
    assert dh.shape[0] == vol.shape[0] == 2 and (cache_root() / "tiny-unet" / ENTRY).is_file()


def test_a_small_store_release_is_a_valid_store_of_the_first_test_samples(module_store, tmp_path):
    from wam.schemas.validate import validate_store

    test = module_store.split_indices("test")
    n = len(test) - 1 if len(test) > 1 else 1  # cuts into the last episode when the split has several samples
    entry = release_store(module_store.path, name="tiny-samples", out=tmp_path / "release", samples=n)
    assert entry["kind"] == "store" and not any(f["path"].startswith(".") for f in entry["files"])
    assert set(read_manifest(str(tmp_path / "release"))) == {"tiny-samples"}
    folder = fetch_artefact("tiny-samples", source=str(tmp_path / "release"))
    assert validate_store(folder) == []
    small = SampleStore.open(folder)
    assert small.n == n and small.split_summary()["test"]["samples"] == n
    for name in ("height", "delta_h", "volume", "action"):
        np.testing.assert_array_equal(small.read(name), module_store.read(name, test[:n]))
    assert "test-split samples" in small.provenance["subset_of"]


def test_the_proposal_model_releases_and_loads_by_name(tmp_path, monkeypatch):
    from wam.plan.diffusion import DiffusionConfig, ProposalModel

    torch.manual_seed(0)
    model = ProposalModel(DiffusionConfig(hidden=32, terrain_dim=16, time_dim=16), device="cpu")
    model.meta = {"data": "simulate", "n_transitions": 10, "n_episodes": 2,
                  "history": [{"stage": "coverage", "steps": 5, "final_loss_ema": 0.5, "seconds": 0.1}]}
    model.save(tmp_path / "proposal")
    entry = release_proposal(tmp_path / "proposal", name="tiny-ddpm", out=tmp_path / "release")
    assert {f["path"] for f in entry["files"]} == {"README.md", "proposal.safetensors", "proposal.json"}
    card = (tmp_path / "release" / "tiny-ddpm" / "README.md").read_text()
    params = sum(t.numel() for t in model.net.state_dict().values())
    assert f"| parameters | {params:,} |" in card and "| coverage | 5 | 0.5 |" in card
    monkeypatch.setenv("WAM_ARTEFACTS_URL", str(tmp_path / "release"))
    loaded = ProposalModel.load("tiny-ddpm", device="cpu")
    for k, v in model.net.state_dict().items():
        assert torch.equal(loaded.net.state_dict()[k], v), k


def test_the_cli_releases_a_run_and_a_store_into_one_folder(released, module_store, tmp_path, capsys):
    run, _, _ = released
    out = tmp_path / "release"
    assert main(["release", str(run), "--name", "wm", "--out", str(out)]) == 0
    assert main(["release", str(module_store.path), "--name", "samples", "--samples", "2", "--out",
                 str(out)]) == 0
    printed = capsys.readouterr().out
    assert "released wm (world-model" in printed and "released samples (store" in printed
    assert set(read_manifest(str(out))) == {"wm", "samples"}
    assert main(["release", str(run), "--name", "Bad/Name", "--out", str(out)]) == 1
    assert "artefact name 'Bad/Name'" in capsys.readouterr().err



def test_a_released_model_evaluates_by_name_and_its_fetched_copy_stays_as_released(
        released, module_store, tmp_path, monkeypatch, capsys):
    import shutil

    run, _, _ = released
    # The run as released from a machine whose training store this one does not have.
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(run, elsewhere)
    config = json.loads((elsewhere / "config.json").read_text())
    config["config"]["data"] = str(tmp_path / "not-here.zarr")
    (elsewhere / "config.json").write_text(json.dumps(config))
    release_world_model(elsewhere, name="tiny-unet", out=tmp_path / "release", data=module_store.path)
    folder = fetch_artefact("tiny-unet", source=str(tmp_path / "release"))
    files = sorted(p.name for p in folder.iterdir())
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "tiny-unet", "--device", "cpu", "-q"]) == 1
    assert "tiny-unet: a released model; the store it was trained on" in capsys.readouterr().err
    assert main(["evaluate", "tiny-unet", "--data", str(module_store.path), "--device", "cpu", "-q"]) == 0
    got = json.loads((tmp_path / "tiny-unet-metrics_test.json").read_text())
    want = json.loads((run / "metrics_test.json").read_text())
    assert got["terrain_mae_m"] == pytest.approx(want["terrain_mae_m"], rel=1e-5)
    assert sorted(p.name for p in folder.iterdir()) == files
    assert fetch_artefact("tiny-unet", source=str(tmp_path / "release")) == folder  # still intact


@pytest.fixture
def http_release(released, tmp_path):
    """The release folder served over HTTP on loopback, as from a web server or a CDN."""
    import functools
    import shutil
    import threading
    from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

    pytest.importorskip("aiohttp")  # fsspec's http filesystem
    root = tmp_path / "site"
    shutil.copytree(released[1], root)

    class Quiet(SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Quiet, directory=str(root)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}", root
    server.shutdown()
    server.server_close()


def test_a_release_on_a_web_server_fetches_like_the_folder(released, http_release, module_store):
    run, _, _ = released
    url, root = http_release
    folder = fetch_artefact("tiny-unet", source=url)
    for rec in json.loads((folder / ENTRY).read_text())["files"]:
        assert _sha256(folder / rec["path"]) == _sha256(root / "tiny-unet" / rec["path"]) == rec["sha256"]
    want = WorldModel.load(run).predict(_inputs(module_store))
    got = WorldModel.load("tiny-unet").predict(_inputs(module_store))
    np.testing.assert_array_equal(got[0], want[0])
    (root / "tiny-unet" / "norm.json").unlink()  # a release published in part
    with pytest.raises(ArtefactError, match=r"tiny-unet: norm\.json is missing at http://127\.0\.0\.1:\d+; "
                                            r"the release there is incomplete"):
        fetch_artefact("tiny-unet", source=url, force=True)
    assert WorldModel.load("tiny-unet").predict(_inputs(module_store))[1].shape == want[1].shape  # kept


def test_an_s3_source_without_s3fs_says_which_extra_installs_it(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "s3fs", None)  # an import of s3fs now fails, as where it is absent
    monkeypatch.delitem(sys.modules["fsspec.registry"]._registry, "s3", raising=False)
    with pytest.raises(ArtefactError, match=r"s3://bucket/release: .*pip install 'wam\[remote\]'"):
        fetch_artefact("tiny-unet", source="s3://bucket/release")
