"""`wam check physics`: the registry, the MinSlope table at a tiny size, the JSON and the errors."""

from __future__ import annotations

import json

import pytest

from wam.check.physics import CheckRow, domains, format_table, register, run_checks
from wam.cli.main import main


def test_domains_register_their_checks(monkeypatch):
    import wam.check.physics as physics

    assert {"minslope", "mpm", "dem", "chrono-style"} <= set(domains())
    monkeypatch.setattr(physics, "_REGISTRY", dict(physics._REGISTRY))  # the toy domain goes again
    calls = []

    @register("toy-domain")
    def toy(size):
        calls.append(size)
        return [CheckRow("conservation", "toy-domain", "one scene", "0 lost", "0 lost", True, 0.0)]

    rows = run_checks(domain="toy-domain", size="full")
    assert calls == ["full"] and rows[0].passed
    table = format_table(rows)
    assert table.splitlines()[0].split() == ["check", "domain", "case", "measured", "expected", "result"]
    assert "pass" in table


def test_minslope_table_passes_its_physics(tmp_path, capsys):
    out = tmp_path / "physics.json"
    rc = main(["check", "physics", "--domain", "minslope", "--size", "small", "--json", str(out)])
    text = capsys.readouterr().out
    assert "repose angle at rest" in text and "symmetry: mirror" in text
    report = json.loads(out.read_text())
    assert report["size"] == "small"
    rows = {(r["check"], r["case"]): r for r in report["rows"]}
    # Everything the relaxation and the scoop bookkeeping promise holds; a local ROI only sees part
    # of a slide that runs up the face, which the table states rather than hides.
    must = [r for (check, case), r in rows.items() if not case.startswith("roi10")]
    assert all(r["passed"] for r in must), [r for r in must if not r["passed"]]
    assert rc == (0 if all(r["passed"] for r in report["rows"]) else 1)
    fills = [r for r in report["rows"] if r["check"].startswith("fill factor")]
    assert fills and all(r["value"] > 0.8 for r in fills)


def test_bad_arguments_are_one_line_errors(capsys):
    assert main(["check", "physics", "--domain", "chrono-x"]) == 1
    assert "no physics checks for domain 'chrono-x'" in capsys.readouterr().err
    assert main(["check", "physics", "--size", "huge"]) == 2  # a usage error
    err = capsys.readouterr().err
    assert "--size" in err and err.count("\n") == 1


@pytest.mark.slow
def test_mpm_rows_run_on_the_cpu():
    pytest.importorskip("newton")
    rows = {(r.check, r.case): r for r in run_checks(domain="mpm", size="small")}
    by_check = {check: r for (check, _), r in rows.items()}
    assert by_check["particle conservation"].passed and by_check["mass conservation per scoop"].passed
    # The bank-volume map's drop closes on the load; the dry-sand cone built at 45 degrees comes to
    # rest within 3 degrees of 34.
    assert by_check["label closure: map drop / loaded volume"].passed
    repose = by_check["repose angle at rest (cone slump)"]
    assert repose.passed, repose  # passing needs every particle below 0.03 m/s


def test_dem_rows_run_on_the_cpu():
    pytest.importorskip("warp")
    table = run_checks(domain="dem", size="small")
    rows = {r.check: r for r in table}
    assert rows["sphere conservation per scoop"].passed, rows["sphere conservation per scoop"]
    # A dry-sand heap poured at the calibration radius stands within 2 degrees of 34, at rest; the
    # settled bed's solid fraction lies in the bulk range.
    assert rows["repose angle at rest (poured heap)"].passed, rows["repose angle at rest (poured heap)"]
    assert rows["packing fraction of a settled bed"].passed, rows["packing fraction of a settled bed"]
    # The bank-volume map (the samples') drops by the loaded volume in every scoop, and so do the
    # samples on the whole workspace.
    closure = rows["label closure: map drop / loaded volume"]
    assert closure.passed and abs(closure.value - 1.0) <= 0.05, closure
    samples = {r.case.split(", ")[-1]: r for r in table
               if r.check == "label closure: sample delta_h / loaded volume"}
    assert samples["global60 samples"].passed, samples["global60 samples"]


def test_chrono_style_cone_comes_to_rest_at_its_angle_and_converted_samples_close_on_their_loads():
    pytest.importorskip("pybullet")
    rows = {r.check: r for r in run_checks(domain="chrono-style", size="small")}
    cone = rows["repose angle at rest (cone slump)"]
    assert cone.passed, cone  # gravel: within 2 degrees of 40, 99 % of spheres slower than 5 mm/s
    closure = rows["label closure: sample delta_h / loaded volume"]
    assert closure.passed and abs(closure.value - 1.0) <= 0.05, closure
