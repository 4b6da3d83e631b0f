from __future__ import annotations

import csv
import dataclasses
import json
import math

import pytest

from wam.cli.main import main
from wam.plan.closed_loop import EpisodeResult
from wam.plan.table_v import paired_n10, table_v, write_outputs


def _ep(policy, episode, n, success, residual, load):
    return EpisodeResult(
        policy,
        episode,
        100 + episode,
        success,
        n,
        n if success else None,
        residual,
        load,
        volumes_m3=[load] * n,
        remaining=[1.0 - (1.0 - residual) * (k + 1) / n for k in range(n)],
        sources={"diffusion": n},
        timing_ms={"total": {"mean": 10.0, "median": 9.0}},
    )


@pytest.fixture
def results():
    return [
        _ep("wam", 0, 500, True, 0.099, 4.8),
        _ep("diffusion-direct", 0, 600, True, 0.098, 4.0),
        _ep("wam", 1, 400, True, 0.097, 5.0),
        _ep("diffusion-direct", 1, 380, True, 0.099, 4.1),
        _ep("wam", 2, 700, True, 0.100, 4.5),
        _ep("diffusion-direct", 2, 1600, False, 0.21, 2.0),
        _ep("wam", 3, 1600, False, 0.15, 3.0),
        _ep("diffusion-direct", 3, 1600, False, 0.30, 2.5),
    ]


def test_table_v_statistics(results):
    rows = {r["policy"]: r for r in table_v(results)}
    w, d = rows["wam"], rows["diffusion-direct"]
    assert (w["success"], w["censored"], w["episodes"]) == (3, 1, 4)
    assert w["mean_n10"] == pytest.approx((500 + 400 + 700) / 3)  # successes only; failure censored
    assert d["mean_n10"] == pytest.approx((600 + 380) / 2)
    assert w["terminal_residual_pct"] == pytest.approx(100 * (0.099 + 0.097 + 0.100 + 0.15) / 4)
    assert d["mean_load_m3"] == pytest.approx((4.0 + 4.1 + 2.0 + 2.5) / 4)


def test_paired_comparison_with_censoring(results):
    p = paired_n10(results, "wam", "diffusion-direct")
    assert p["pairs"] == 4 and p["both_success"] == 2
    assert (p["a_better"], p["b_better"], p["both_failed"]) == (2, 1, 1)  # ep 2: a success beats a failure
    assert p["n10_reduction_pct_both"] == pytest.approx(100 * (490 - 450) / 490)
    assert paired_n10(results, "wam", "sac") is None


def test_outputs_written(results, tmp_path):
    summary = write_outputs(results, tmp_path)
    assert len(summary["table"]) == 2
    with open(tmp_path / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and {r["policy"] for r in rows} == {"wam", "diffusion-direct"}
    assert "Diffusion-5+WM | 3/4" in (tmp_path / "table5.md").read_text()
    assert json.loads((tmp_path / "paired.json").read_text())["pairs"][0]["a"] == "wam"
    # The equal-scoop table: every episode compared after the fewest scoops any ran (380).
    progress = (tmp_path / "progress.md").read_text()
    assert "after the first 380 scoops" in progress and "wam reproduce table5" in progress
    wam = [r for r in results if r.policy == "wam"]
    row = next(line for line in progress.splitlines() if line.startswith("| Diffusion-5+WM |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "4" and cells[4:] == ["9.0", "3/4"]
    assert float(cells[2]) == pytest.approx(sum(100 * r.remaining[379] for r in wam) / 4, abs=0.05)
    assert float(cells[3]) == pytest.approx(sum(r.mean_load_m3 for r in wam) / 4, abs=0.005)
    for png in ("paired_n10.png", "residual_vs_scoops.png"):
        assert (tmp_path / png).stat().st_size > 1000
    # Only pairs with episodes of both policies get a scatter.
    assert not list(tmp_path.glob("paired_n10_*_vs_*.png"))


def test_each_pair_with_data_gets_its_scatter(results, tmp_path):
    names = {"wam": "geometric-wm", "diffusion-direct": "geometric-heuristic"}
    renamed = [dataclasses.replace(r, policy=names[r.policy]) for r in results]
    write_outputs(renamed, tmp_path)
    assert (tmp_path / "paired_n10_geometric-wm_vs_geometric-heuristic.png").stat().st_size > 1000
    assert not (tmp_path / "paired_n10.png").exists()


def test_cli_evaluate_resumes(tmp_path, capsys):
    out = tmp_path / "t5"
    args = [
        "plan",
        "evaluate",
        "--policies",
        "geometric-heuristic",
        "--episodes",
        "1",
        "--max-scoops",
        "3",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    first = (out / "episodes.jsonl").read_text().splitlines()
    assert len(first) == 1 and json.loads(first[0])["n_scoops"] == 3
    assert main(args) == 0  # nothing left to run: the journal is reused, not extended
    assert (out / "episodes.jsonl").read_text().splitlines() == first
    table = (out / "table5.md").read_text()
    assert "Geometric-heuristic | 0/1" in table
    assert main(["plan", "evaluate", "--policies", "wam", "--episodes", "1", "--out", str(out)]) == 1
    assert "--proposal" in capsys.readouterr().err
    assert not math.isnan(json.loads(first[0])["mean_load_m3"])
