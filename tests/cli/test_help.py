"""Every subcommand speaks the one vocabulary: help on every option, defaults shown, shared flags alike."""

from __future__ import annotations

import argparse

import pytest

from wam.cli.main import build_parser, main


def leaves(parser: argparse.ArgumentParser, path=()) -> dict[tuple[str, ...], argparse.ArgumentParser]:
    """``{("generate", "minslope"): parser, ...}`` of every runnable subcommand."""
    out = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                if sub.get_default("_run") is not None:
                    out[(*path, name)] = sub
                out.update(leaves(sub, (*path, name)))
    return out


COMMANDS = leaves(build_parser())
# Commands that draw random numbers (simulation, initialisation, sampling) take --seed.
RANDOM = {("demo",), ("train",), ("generate", "minslope"), ("generate", "mpm"), ("generate", "field-logs"),
          ("plan", "train-proposal"), ("plan", "train-sac"), ("bench", "train"), ("bench", "minslope"),
          ("bench", "mpm"), ("bench", "field"), ("generate", "dem"), ("bench", "dem"),
          ("generate", "chrono-style"), ("bench", "chrono-style")}
# Long jobs take -q/--quiet and --no-progress.
LONG = {("train",), ("generate", "minslope"), ("generate", "mpm"), ("generate", "field-logs"),
        ("convert", "field-logs"), ("plan", "evaluate"), ("plan", "train-proposal"), ("plan", "train-sac"),
        ("validate",), ("generate", "dem")}


def options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in parser._actions for s in a.option_strings
            if not isinstance(a, argparse._HelpAction)}


def test_every_command_is_found():
    assert RANDOM | LONG <= set(COMMANDS)
    assert len(COMMANDS) >= 20


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=" ".join)
def test_every_option_has_help_and_the_shared_flags_mean_one_thing(path):
    parser = COMMANDS[path]
    flags = options(parser)
    for action in parser._actions:
        if not isinstance(action, argparse._HelpAction):
            assert action.help and len(action.help) > 8, f"{path} {action.option_strings}: no help"
    if "--device" in flags:
        assert flags["--device"].default == "auto"
        with pytest.raises(argparse.ArgumentTypeError):
            flags["--device"].type("tpu")
    if "--roi" in flags:
        roi = flags["--roi"]
        assert roi.metavar == "SIDE_M" and set(roi.choices) <= {5, 10, 60} and "metres" in roi.help
    if "-q" in flags or "--quiet" in flags:
        assert flags["-q"] is flags["--quiet"]
    assert "--time-budget" not in flags  # seconds are --time-budget-s everywhere
    if "--time-budget-s" in flags:
        assert flags["--time-budget-s"].dest == "time_budget_s"
    if path in RANDOM:
        assert "--seed" in flags and flags["--seed"].default == 0
    if path in LONG:
        assert {"-q", "--quiet", "--no-progress"} <= set(flags)


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=" ".join)
def test_help_shows_the_defaults(path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")  # no line breaks inside a default
    assert main([*path, "--help"]) == 0
    text = capsys.readouterr().out
    parser = COMMANDS[path]
    for action in parser._actions:
        default = action.default
        if action.option_strings and default not in (None, False, argparse.SUPPRESS) and not action.required:
            if isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction)):
                continue
            assert f"(default: {default})" in " ".join(text.split()), f"{action.option_strings} in {path}"


def test_train_flags_come_from_the_config_dataclass():
    import dataclasses

    from wam.train.config import TrainConfig

    flags = options(COMMANDS[("train",)])
    defaults = {a.dest: a.default for a in flags.values()}
    for f in dataclasses.fields(TrainConfig):
        if f.metadata.get("cli", True) and f.name in defaults and f.name != "data":
            assert defaults[f.name] == f.default, f.name
    assert flags["--patience"].dest == "early_stop_patience" and flags["--no-balance"].dest == "balanced"
