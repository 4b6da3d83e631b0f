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
