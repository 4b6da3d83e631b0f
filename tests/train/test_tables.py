"""``wam train`` -> ``wam evaluate`` -> ``wam table`` end to end, and every table kind.

One tiny run is trained and evaluated through the CLI; its real metrics JSON is then copied into fake
run folders that differ only in the fields a table groups by (model, inputs, ROI, domain).
"""

from __future__ import annotations

import csv
import json

import pytest
import torch

from wam.cli.main import main
from wam.errors import InputError
from wam.train.checkpoint import read_history
from wam.train.tables import PAPER_ARCH, build_table, load_run_metrics, write_table


@pytest.fixture(scope="module")
def evaluated_run(module_store, tmp_path_factory):
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("cli") / "run"
    # The CLI's --model takes a registered name; the smallest registered model keeps this fast.
    assert main(["train", "--data", str(module_store.path), "--model", "unet", "--out", str(run),
                 "--epochs", "1", "--batch-size", "8", "--device", "cpu"]) == 0
    assert main(["evaluate", str(run), "--split", "val", "--device", "cpu", "--latency"]) == 0
    assert main(["evaluate", str(run), "--split", "test", "--device", "cpu", "--no-latency"]) == 0
    return run


def _fake(src, dst, **fields):
    dst.mkdir(parents=True)
    for split in ("val", "test"):
        record = json.loads((src / f"metrics_{split}.json").read_text())
        record.update(fields)
        (dst / f"metrics_{split}.json").write_text(json.dumps(record))
    return dst


def test_evaluate_writes_physical_metrics(evaluated_run, module_store):
    m = load_run_metrics(evaluated_run, split="val")
    assert m["model"] == "unet" and m["inputs"] == "H+N+A" and m["roi_cells"] == 16
    assert m["split_n"] == len(module_store.split_indices("val"))
    assert m["train_n"] == len(module_store.split_indices("train"))
    assert 0 < m["terrain_mae_m"] < 5 and 0 <= m["changed_iou"] <= 1 and m["volume_mae_m3"] >= 0
    assert m["latency_b1_ms"] > 0 and m["latency_b5_ms"] > 0 and m["parameters"] > 1e6
    assert "latency_b5_ms" not in load_run_metrics(evaluated_run, split="test")
    assert len(read_history(evaluated_run)) == 1


def test_architecture_table_puts_the_paper_beside_ours(evaluated_run, tmp_path, capsys):
    runs = [_fake(evaluated_run, tmp_path / n, model=n) for n in ("dignet-l", "terrain-jepa")]
    out = str(tmp_path / "t")
    assert main(["table", *map(str, [evaluated_run, *runs]), "--kind", "arch", "--out", out]) == 0
    md = (tmp_path / "t" / "arch.md").read_text()
    assert "DigNet++ L" in md and "4.237" in md and "0.928" in md and "10.48" in md and "U-Net" in md
    rows = list(csv.reader(open(tmp_path / "t" / "arch.csv")))
    assert rows[0][0] == "Model" and len(rows) == 4
    ours = load_run_metrics(evaluated_run)
    assert float(rows[1][1]) == pytest.approx(ours["terrain_mae_m"] * 1e3)
    assert float(rows[1][2]) == PAPER_ARCH["unet"][0]
    assert "wrote markdown" in capsys.readouterr().out


def test_spatial_and_input_ablations_render_with_charts(evaluated_run, tmp_path):
    scopes = [_fake(evaluated_run, tmp_path / f"r{r}", roi_cells=r) for r in (25, 50, 300)]
    paths = write_table("spatial", scopes, tmp_path / "s")
    md = paths["markdown"].read_text()
    assert md.index("ROI-5") < md.index("ROI-10") < md.index("Global-60") and "23.73" in md
    assert paths["png"].stat().st_size > 1000
    ours = load_run_metrics(evaluated_run)
    inputs = {"H": 2.0, "H+N": 1.8, "H+A": 1.0, "H+N+A": 0.9}  # scale ours so the changes are known
    runs = [_fake(evaluated_run, tmp_path / k.replace("+", ""), inputs=k,
                  terrain_mae_m=ours["terrain_mae_m"] * f, changed_mae_m=ours["changed_mae_m"] * f,
                  volume_mae_m3=ours["volume_mae_m3"] * f) for k, f in inputs.items()]
    paths = write_table("inputs", runs[::-1], tmp_path / "i")
    md = paths["markdown"].read_text()
    assert md.index("| H |") < md.index("| H+N |") < md.index("| H+A |") < md.index("| H+N+A |")
    changes = list(csv.reader(open(paths["changes_csv"])))
    h_to_ha = next(r for r in changes if r[0] == "H -> H+A" and r[1] == "terrain MAE")
    assert h_to_ha[2] == "-50.00%" and h_to_ha[3] == "-43.20%"
    assert paths["png"].stat().st_size > 1000


def test_cross_domain_table_uses_test_metrics_and_known_domains(evaluated_run, tmp_path):
    a = _fake(evaluated_run, tmp_path / "ms", domain="minslope")
    b = _fake(evaluated_run, tmp_path / "mpm", domain="mpm")
    (tables,) = [build_table("cross-domain", [load_run_metrics(r, prefer=("test",)) for r in (a, b)])]
    md = tables[0].markdown()
    assert "MinSlope" in md and "72,241" in md and "Newton MPM" in md and "0.641" in md
    paths = write_table("cross-domain", [a, b], tmp_path / "c")
    rows = list(csv.reader(open(paths["csv"])))
    test = json.loads((a / "metrics_test.json").read_text())
    assert int(rows[1][4]) == test["split_n"] and rows[1][6] == str(test["terrain_mae_m"])
    # The model-free baselines stand beside each row (the tiny run may or may not beat them).
    assert rows[0][12:] == ["no-change terrain MAE (m)", "mean-volume MAE (m^3)"]
    assert float(rows[1][12]) == test["no_change_terrain_mae_m"] > 0


def test_missing_metrics_is_a_clear_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="run `wam evaluate"):
        write_table("arch", [tmp_path / "empty"], tmp_path / "o")
    with pytest.raises(InputError, match="unknown table kind"):
        build_table("nope", [{}])


def test_cli_reports_errors_in_one_line(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path), "--device", "cpu"]) == 1
    assert "not a trained run folder" in capsys.readouterr().err
    missing = str(tmp_path / "none")
    assert main(["train", "--data", missing, "--out", str(tmp_path / "r"), "--device", "cpu"]) == 1
    err = capsys.readouterr().err
    assert f"{missing}: store_missing: not a directory" in err and err.count(missing) == 1


def test_evaluate_draws_predictions_beside_the_truth(evaluated_run, tmp_path, capsys):
    png = tmp_path / "pred.png"
    assert main(["evaluate", str(evaluated_run), "--split", "val", "--device", "cpu", "--no-latency",
                 "--out", str(tmp_path / "m.json"), "--png", str(png), "--samples", "3"]) == 0
    assert png.stat().st_size > 5000 and f"wrote {png}" in capsys.readouterr().out
