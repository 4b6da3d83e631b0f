"""``wam generate mpm`` end to end: a tiny run writes a store that ``validate_store`` accepts."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("newton")


def test_generate_mpm_writes_a_valid_store(tmp_path):
    from wam.cli.main import main
    from wam.schemas.store import SampleStore
    from wam.schemas.validate import validate_store

    out = tmp_path / "mpm.zarr"
    rc = main(["generate", "mpm", "--out", str(out), "--episodes", "2", "--scoops", "2", "--envs", "2",
               "--section", "8", "--spacing", "0.4", "--seed", "5"])
    assert rc == 0
    assert validate_store(out) == []
    store = SampleStore.open(out)
    # Every scoop is kept: with the section walls' bottom on the ground plane, 5 particles of pile 0
    # fell through it in its second scoop here, and the generator now ends such an episode early.
    assert len(store) == 4 and store.domain == "mpm"
    prov = store.provenance
    assert prov["simulator"]["newton"] and prov["simulator"]["warp"]
    assert prov["config"]["settings"]["spacing_m"] == 0.4
    vol = store.read("volume")
    # Every scoop cuts into a face: the section is placed on the face toe with open ground in front
    # (a section centred on MinSlope's anchor, inside the pile, loaded nothing on a GPU run).
    assert np.all(np.isfinite(vol)) and np.all(vol > 0.1), vol
    # The remaining ratio is the share of the pile's particles not loaded yet: 1 before the first
    # scoop, then lower by the first load.
    ratio, step = store.read("remaining_ratio"), store.read("step")
    assert np.all(ratio[step == 0] == 1.0), ratio
    assert np.all((ratio[step == 1] > 0.5) & (ratio[step == 1] < 1.0)), ratio
    assert not (tmp_path / "mpm.zarr.ckpt").exists()  # checkpoints go once their episodes are stored
    # Resuming a finished store adds nothing.
    assert main(["generate", "mpm", "--out", str(out), "--episodes", "2", "--scoops", "2", "--envs", "2",
                 "--section", "8", "--spacing", "0.4", "--seed", "5"]) == 0
    assert len(SampleStore.open(out)) == 4
    # A store of another generator version (older maps and physics) is never resumed.
    import json
    import shutil

    from wam.datagen.mpm.generate import GENERATOR_VERSION, generate_mpm
    from wam.errors import InputError
    from wam.schemas.store.attributes import decode_attrs, encode_attrs

    assert prov["generator_version"] == GENERATOR_VERSION
    old = tmp_path / "old.zarr"
    shutil.copytree(out, old)
    meta = json.loads((old / "zarr.json").read_text())
    attrs = decode_attrs(meta["attributes"])
    del attrs["provenance"]["generator_version"]  # a store from before the version
    meta["attributes"] = encode_attrs(attrs)
    (old / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="generator version 1"):
        generate_mpm(old, episodes=3, scoops=2, envs=2, section_m=8.0, seed=5, progress=False)
    assert len(SampleStore.open(old)) == 4


def test_particles_through_the_ground_end_the_episode(tmp_path, monkeypatch):
    """A scoop after which particles lie below the ground is dropped with the rest of its episode;
    the other pile of the batch goes on, and the store stays valid (one GPU scoop in 520 leaked)."""
    import wam.datagen.mpm.generate as gen
    from wam.datagen.mpm.scoop import below_ground_mask
    from wam.schemas.store import SampleStore
    from wam.schemas.validate import validate_store

    real, calls = gen.run_scoops, []

    def leaking_run_scoops(scene, trajectories, grids, **kw):
        outcomes = real(scene, trajectories, grids, **kw)
        calls.append([t is not None for t in trajectories])
        if len(calls) == 2:  # pile 0's second scoop: three of its particles end 5 m under the ground
            q = scene.state.particle_q.numpy()
            first = scene.envs[0].first
            q[first + np.flatnonzero(scene.active_mask(0))[:3], 2] = -5.0
            scene.state.particle_q.assign(q)
            scene._particles_changed()
            outcomes[0].leaked_particles = int(below_ground_mask(scene, 0).sum())
            assert outcomes[0].leaked_particles == 3
        return outcomes

    monkeypatch.setattr(gen, "run_scoops", leaking_run_scoops)
    out = tmp_path / "mpm.zarr"
    gen.generate_mpm(out, episodes=2, scoops=3, envs=2, section_m=8.0, seed=5, progress=False,
                     settings=gen.COARSE.with_(spacing_m=0.4))
    assert validate_store(out) == []
    table = SampleStore.open(out).episodes_table()
    assert table["n_samples"].tolist() == [1, 3]
    # After the leak pile 0 only settles; the leaked particles left the model.
    assert calls == [[True, True], [True, True], [False, True]]
