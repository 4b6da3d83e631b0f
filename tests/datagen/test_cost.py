"""The generation cost model: fitted to measured points, predicting a run; the bench that measures them."""

from __future__ import annotations

import json

import pytest

from wam.cli.main import main
from wam.datagen.cost import ScalingPoint, fit_cost_model, load_record
from wam.errors import InputError


def _point(workers, *, scoops=400, worker_cpu_s=0.04, writer_cpu_s=0.001, efficiency=0.8):
    # A run that reached `efficiency` of the workers' limit on a 2-core host.
    seconds = scoops * worker_cpu_s / min(workers, 2) / efficiency
    cpu = {"simulate": 0.9 * worker_cpu_s * scoops, "policy": 0.05 * worker_cpu_s * scoops,
           "convert": 0.04 * worker_cpu_s * scoops, "check": 0.01 * worker_cpu_s * scoops,
           "write": writer_cpu_s * scoops}
    return ScalingPoint(workers=workers, scoops=scoops, seconds=seconds, start_s=0.5, cpu_s=cpu,
                        load_average=1.0)


def test_the_model_recovers_the_costs_and_caps_at_the_writer_and_the_cores():
    model = fit_cost_model([_point(1), _point(2, scoops=800)], cores=2)
    assert model.worker_cpu_s == pytest.approx(0.04)
    assert model.writer_cpu_s == pytest.approx(0.001)
    assert model.efficiency == pytest.approx(0.8)
    # 16 workers on a 16-core host: 0.8 * 16 / 0.04 scoops/s; a third worker on the 2-core host adds none.
    assert model.rate(16, cores=16) == pytest.approx(320.0)
    assert model.rate(3) == pytest.approx(model.rate(2))
    # 100 hosts of 16 workers would make 40,000 scoops/s; the one writer takes 1,000.
    assert model.rate(16, hosts=100, cores=16) == pytest.approx(0.8 * 1000.0)
    assert model.seconds(32_000, 16, cores=16) == pytest.approx(0.5 + 100.0)


def test_a_record_that_is_not_one_is_named(tmp_path):
    bad = tmp_path / "r.json"
    bad.write_text(json.dumps({"points": [{"workers": 1}]}))
    with pytest.raises(InputError, match=r"r\.json: not a scaling record"):
        load_record(bad)
    with pytest.raises(InputError, match="no such scaling record"):
        load_record(tmp_path / "missing.json")
    with pytest.raises(InputError, match="at least one"):
        fit_cost_model([], cores=2)


def test_the_scaling_bench_records_points_that_the_cost_command_reads(tmp_path, capsys):
    record, plot = tmp_path / "scaling.json", tmp_path / "scaling.png"
    rc = main(["bench", "minslope", "--workers", "1,2", "--scoops", "4", "--roi", "5",
               "--record", str(record), "--plot", str(plot)])
    out = capsys.readouterr().out
    assert rc == 0 and "same samples for every worker count: yes" in out
    points, host, settings = load_record(record)
    assert [p.workers for p in points] == [1, 2] and all(p.scoops == 4 for p in points)
    assert host["cores"] >= 1 and settings["same_samples"] is True
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rc = main(["bench", "cost", str(record), "--scoops", "1000000", "--workers", "15", "--cores", "16"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "1000000 scoops with 15 workers x 1 host(s) of 16 cores" in out and "at e = 1" in out
    assert main(["bench", "cost", str(tmp_path / "none.json")]) == 1
    assert "no such scaling record" in capsys.readouterr().err
