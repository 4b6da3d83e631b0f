"""`wam generate minslope`: a valid store, identical arrays for any worker count, resume, strata, splits."""

from __future__ import annotations

import numpy as np
import pytest

from wam.cli.main import main
from wam.datagen.minslope.generate import GenerateConfig, episode_specs, generate
from wam.datagen.minslope.piles import geometries
from wam.errors import InputError
from wam.schemas.store import SampleStore
from wam.schemas.validate import validate_store

ARRAYS = (
    "height",
    "delta_h",
    "sweep",
    "dig_depth",
    "volume",
    "action",
    "episode",
    "step",
    "split",
    "roi_pose",
)
CONFIG = GenerateConfig(episodes=4, seed=11, roi="roi10", max_scoops=10)


def _arrays(path):
    store = SampleStore.open(path)
    return {name: store.read(name) for name in ARRAYS}


@pytest.fixture(scope="module")
def serial_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("ms") / "k1"
    summary = generate(out, CONFIG, workers=1, progress=False)
    return out, summary


def test_generate_writes_a_valid_store(serial_store):
    out, summary = serial_store
    assert validate_store(out, progress=False) == []
    store = SampleStore.open(out)
    assert len(store) == summary["samples"] == summary["scoops"] == 40
    assert store.domain == "minslope" and store.roi_cells == 50
    prov = store.provenance
    assert prov["generator"] == "wam.datagen.minslope" and prov["seed"] == 11 and "wam_version" in prov
    vol = store.read("volume")
    assert np.all(vol >= 0) and np.all(vol <= 1.1 * 6.0 + 1e-6)  # sand loads up to 1.1 of heaped capacity


def test_two_workers_give_identical_arrays(serial_store, tmp_path):
    out, _ = serial_store
    parallel = tmp_path / "k2"
    generate(parallel, CONFIG, workers=2, progress=False)
    a, b = _arrays(out), _arrays(parallel)
    for name in ARRAYS:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


def test_a_killed_run_resumes(serial_store, tmp_path, monkeypatch):
    import wam.datagen.minslope.generate as gen

    out, _ = serial_store
    partial = tmp_path / "resume"
    real = gen.simulate_episode

    def dies_at_episode_2(spec, config):
        if spec.episode == 2:
            raise KeyboardInterrupt  # the run is killed while simulating episode 2
        return real(spec, config)

    monkeypatch.setattr(gen, "simulate_episode", dies_at_episode_2)
    with pytest.raises(KeyboardInterrupt):
        generate(partial, CONFIG, workers=1, progress=False, batch=1)
    assert len(SampleStore.open(partial)) == 20  # episodes 0 and 1 committed
    monkeypatch.setattr(gen, "simulate_episode", real)
    resumed = generate(partial, CONFIG, workers=1, progress=False)
    assert resumed["simulated_episodes"] == 2
    a, b = _arrays(out), _arrays(partial)
    for name in ARRAYS:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


def test_rerunning_the_same_command_simulates_nothing(serial_store):
    out, _ = serial_store
    before = _arrays(out)
    again = generate(out, CONFIG, workers=1, progress=False)
    assert again["simulated_episodes"] == 0
    after = _arrays(out)
    for name in ARRAYS:
        assert np.array_equal(before[name], after[name], equal_nan=True)


def test_splits_follow_the_geometry(serial_store):
    specs = episode_specs(GenerateConfig(episodes=40, seed=0))
    for s in specs:
        assert s.pile.split == s.split and geometries(s.split)[s.pile.index] == s.pile
    counts = {k: sum(s.split == k for s in specs) for k in ("train", "val", "test")}
    assert counts == {"train": 28, "val": 6, "test": 6}
    out, _ = serial_store
    store = SampleStore.open(out)
    split = store.read("split")
    episode = store.read("episode")
    by_episode = {int(e): int(split[episode == e][0]) for e in np.unique(episode)}
    code = {"train": 0, "val": 1, "test": 2}
    assert by_episode == {s.episode: code[s.split] for s in episode_specs(CONFIG)}


def test_every_volume_stratum_holds_ten_percent(tmp_path):
    out = tmp_path / "strata"
    summary = generate(out, GenerateConfig(episodes=3, seed=5, max_scoops=60), workers=2, progress=False)
    assert min(summary["strata"]) >= 0.10, summary["strata"]


def test_cli_generate_and_bench(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(
        [
            "generate",
            "minslope",
            "--out",
            str(out),
            "--episodes",
            "2",
            "--max-scoops",
            "3",
            "--seed",
            "2",
            "--roi",
            "5",
            "--no-progress",
        ]
    )
    assert rc == 0 and SampleStore.open(out).roi_cells == 25
    assert "wrote 6 samples" in capsys.readouterr().out
    assert main(["bench", "minslope", "--workers", "1", "--scoops", "20"]) == 0
    assert "scoops/s" in capsys.readouterr().out
    assert main(["generate", "minslope", "--out", str(out), "--episodes", "2", "--roi", "7x"]) == 2


def test_a_store_of_another_generator_version_is_not_resumed(serial_store, tmp_path):
    import json
    import shutil

    from wam.datagen.minslope.generate import GENERATOR_VERSION

    out, _ = serial_store
    assert SampleStore.open(out).provenance["generator_version"] == GENERATOR_VERSION
    old = tmp_path / "old"
    shutil.copytree(out, old)
    meta = json.loads((old / "zarr.json").read_text())
    provenance = json.loads(meta["attributes"]["provenance"])
    del provenance["generator_version"]  # a store from before the version
    meta["attributes"]["provenance"] = json.dumps(provenance)
    (old / "zarr.json").write_text(json.dumps(meta))
    assert "generator_version" not in SampleStore.open(old).provenance
    with pytest.raises(InputError, match="generator version 1"):
        generate(old, CONFIG, workers=1, progress=False)
