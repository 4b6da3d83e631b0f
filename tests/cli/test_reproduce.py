"""``wam reproduce``: the targets file, the plain commands, and a tiny MinSlope row run end to end."""

from __future__ import annotations

from pathlib import Path

import pytest

from wam.cli.main import build_parser, main
from wam.cli.reproduce import _leaf_commands
from wam.reproduce import load_spec, render_commands
from wam.reproduce.markdown import DOCS_WORKERS
from wam.reproduce.runner import dependencies

DOCS = Path(__file__).resolve().parents[2] / "docs" / "reproduce.md"
TINY = ["--set", "episodes=4", "--set", "max_scoops=10", "--set", "row_model=unet", "--set", "epochs=1",
        "--set", "device=cpu", "--set", "workers=1", "--set", "evaluate_flag=--no-latency"]


def test_help_lists_every_target(capsys):
    assert main(["reproduce", "--help"]) == 0
    out = capsys.readouterr().out
    targets = ("prediction-tables", "table5", "minslope-row", "mpm-row", "field-row", "dem-row", "chrono-row",
               "speed", "release")
    for name in targets:
        assert f"  {name} " in out


def test_every_step_parses_with_the_real_wam_parser():
    """The flags of the targets file are the subcommands' real flags, budget flags included."""
    spec = load_spec(overrides={"evaluate_flag": "--no-latency"})
    parser = build_parser()
    leaves = _leaf_commands(parser)
    checked = 0
    for target in spec.targets.values():
        for step in target.steps:
            if not any(step.invokes(words) for words in leaves):
                continue  # a domain command not in this installation (reported by --list)
            flag = next((f for words, f in spec.budget_flags.items() if step.invokes(words)), None)
            for argv in [list(step.argv[1:])] + ([[*step.argv[1:], flag, "60"]] if flag else []):
                try:
                    parser.parse_args(argv)
                except SystemExit:
                    pytest.fail(f"step {step.name}: `wam {' '.join(argv)}` does not parse")
                checked += 1
    assert checked > 60


def test_docs_list_the_commands_of_the_targets_file():
    text = DOCS.read_text()
    assert render_commands(load_spec(overrides={"workers": DOCS_WORKERS})) in text, (
        "docs/reproduce.md is out of date: paste the output of `wam reproduce --markdown` into it")


def test_dry_run_prints_the_plain_commands_with_overrides(tmp_path, capsys):
    assert main(["reproduce", "table5", "--dry-run", "--work", str(tmp_path), "--set", "sac_steps=1000"]) == 0
    lines = capsys.readouterr().out.splitlines()
    spec = load_spec(work=tmp_path, overrides={"sac_steps": "1000"})
    assert lines == [s.command for s in spec.target("table5").steps]
    assert any(line.startswith("wam plan train-sac ") and "--steps 1000" in line for line in lines)
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("argv, message", [
    (["reproduce", "no-such-target"], "unknown reproduce target 'no-such-target'"),
    (["reproduce", "table5", "--set", "epoch=3"], "unknown reproduce variable(s) epoch"),
    (["reproduce", "table5", "--set", "epochs"], "expected NAME=VALUE"),
    (["reproduce"], "name a target"),
])
def test_bad_input_is_one_line(argv, message, capsys):
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_a_step_reads_the_outputs_of_the_steps_before_it():
    steps = {s.name: s for s in load_spec().target("minslope-row").steps}
    deps = dependencies(steps.values())
    assert deps["train-minslope"] == {"minslope-roi10"}
    assert {"train-minslope", "evaluate-minslope-dignet-l-test"} <= deps["table-minslope-row"]
    assert "validate-minslope-roi10" not in deps["table-minslope-row"]


def test_a_tiny_minslope_row_runs_stops_in_its_budget_and_resumes(tmp_path, capsys):
    work = ["--work", str(tmp_path)]
    # A budget too short for the row: it stops with steps left (exit 3), nothing stamped as done.
    assert main(["reproduce", "minslope-row", *work, *TINY, "--time-budget-s", "6", "-q"]) == 3
    assert "run the same command again" in capsys.readouterr().out
    assert not (tmp_path / "tables").exists()

    assert main(["reproduce", "minslope-row", *work, *TINY, "-q"]) == 0
    assert "complete (" in capsys.readouterr().out
    row = tmp_path / "tables" / "minslope" / "cross_domain.md"
    metrics = tmp_path / "runs" / "minslope-unet" / "metrics_test.json"
    assert "MinSlope" in row.read_text() and metrics.stat().st_size > 0
    stamp = metrics.stat().st_mtime_ns

    # Run again: every step is done and skipped, nothing is rewritten.
    assert main(["reproduce", "minslope-row", *work, *TINY, "-q"]) == 0
    out = capsys.readouterr().out
    assert out.count("done, skipped") == 6 and "(0 run, 6 already done)" in out
    assert metrics.stat().st_mtime_ns == stamp
    assert main(["reproduce", "minslope-row", "--dry-run", *work, *TINY]) == 0
    assert all(line.startswith("# done: wam ") for line in capsys.readouterr().out.splitlines())

    # A lost output re-runs its step and the step that reads it, and only those.
    metrics.unlink()
    assert main(["reproduce", "minslope-row", *work, *TINY, "-q"]) == 0
    out = capsys.readouterr().out
    assert "(2 run, 4 already done)" in out
    assert "[evaluate-minslope-unet-test] wam evaluate" in out and "[table-minslope-row] wam table" in out
    assert metrics.stat().st_size > 0
