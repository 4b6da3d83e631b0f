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
    rc = main(["generate", "mpm", "--out", str(out), "--episodes", "2", "--scoops", "1", "--envs", "2",
               "--section", "8", "--spacing", "0.4", "--seed", "5"])
    assert rc == 0
    assert validate_store(out) == []
    store = SampleStore.open(out)
    assert len(store) == 2 and store.domain == "mpm"
    prov = store.provenance
    assert prov["simulator"]["newton"] and prov["simulator"]["warp"]
    assert prov["config"]["settings"]["spacing_m"] == 0.4
    vol = store.read("volume")
    # Every scoop cuts into a face: the section is placed on the face toe with open ground in front
    # (a section centred on MinSlope's anchor, inside the pile, loaded nothing on a GPU run).
    assert np.all(np.isfinite(vol)) and np.all(vol > 0.1), vol
    ratio = store.read("remaining_ratio")
    assert np.all((ratio > 0.5) & (ratio <= 1.01)), ratio
    assert not (tmp_path / "mpm.zarr.ckpt").exists()  # checkpoints go once their episodes are stored
    # Resuming a finished store adds nothing.
    assert main(["generate", "mpm", "--out", str(out), "--episodes", "2", "--scoops", "1", "--envs", "2",
                 "--section", "8", "--spacing", "0.4", "--seed", "5"]) == 0
    assert len(SampleStore.open(out)) == 2
