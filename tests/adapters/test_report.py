"""The conversion report shared by the Chrono and field-log converters: its JSON and its summary."""

from __future__ import annotations

import json

import pytest

from wam.adapters.chrono import ChronoReport
from wam.adapters.chrono.convert import ScoopRecord
from wam.adapters.field.convert import REPORT_TERMS, EventRecord
from wam.adapters.report import ConversionReport
from wam.errors import InputError


def test_a_chrono_report_names_runs_and_scoops(tmp_path):
    report = ChronoReport("s", ["/data/run_a", "/data/run_b"])
    report.records += [ScoopRecord("/data/run_a", 0, 3, 40, "converted", episode=0, volume_m3=1.5),
                       ScoopRecord("/data/run_b", 2, 50, 71, "skipped", "no cut")]
    report.seconds = 2.04
    assert report.summary().splitlines() == [
        "2 scoop(s) found in 2 run(s): 1 converted, 1 skipped, in 2.0 s",
        "  skipped run_b scoop 2 [frames 50..71]: no cut",
    ]
    report.write(tmp_path / "r.json")
    saved = json.loads((tmp_path / "r.json").read_text())
    assert list(saved) == ["store", "runs", "seconds", "converted", "skipped", "scoops"]
    assert saved["runs"] == ["/data/run_a", "/data/run_b"] and saved["converted"] == saved["skipped"] == 1
    assert [s["reason"] for s in saved["scoops"]] == ["", "no cut"] and saved["scoops"][0]["first_frame"] == 3


def test_a_field_report_names_bags_events_and_counts_missing_labels(tmp_path):
    report = ConversionReport("s", ["/logs/day1.mcap"], terms=REPORT_TERMS)
    report.records += [EventRecord("/logs/day1.mcap", 0, 10.0, 30.0, "converted", volume_valid=False),
                       EventRecord("/logs/day1.mcap", 1, 40.0, 61.25, "converted", volume_valid=True),
                       EventRecord("/logs/day1.mcap", 2, 70.0, 90.0, "skipped", "no keyframe scan")]
    assert report.summary().splitlines() == [
        "3 loading event(s) found in 1 bag(s): 2 converted (1 without a volume label), 1 skipped, in 0.0 s",
        "  skipped day1.mcap event 2 [70.0 s, 90.0 s]: no keyframe scan",
    ]
    report.write(tmp_path / "new" / "r.json")
    saved = json.loads((tmp_path / "new" / "r.json").read_text())
    assert list(saved) == ["store", "bags", "seconds", "converted", "skipped", "without_label", "salvaged",
                           "events"]
    assert saved["salvaged"] == [] and saved["without_label"] == 1
    assert [e["index"] for e in saved["events"]] == [0, 1, 2]


def test_a_report_that_cannot_be_written_is_one_line(tmp_path):
    (tmp_path / "r.json").mkdir()
    with pytest.raises(InputError, match=r"r\.json: cannot write it"):
        ChronoReport("s", []).write(tmp_path / "r.json")
