"""The reproduce targets as data: ``targets.yaml`` read into :class:`Target` and :class:`Step` objects.

A step is one plain ``wam ...`` command and the files it writes; a target is an ordered list of
steps. Every word of a command is formatted with the variables (the file's defaults, ``work`` and
the user's overrides), so the commands printed by ``wam reproduce --dry-run`` are exactly the ones run.
"""

from __future__ import annotations

import fnmatch
import itertools
import json
import os
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from wam.errors import InputError

__all__ = ["OUTPUT_KINDS", "TARGETS_FILE", "Output", "Spec", "Step", "Target", "load_spec"]

TARGETS_FILE = Path(__file__).with_name("targets.yaml")
OUTPUT_KINDS = ("store", "run", "file", "dir")
# `wam train` statuses of a run that has nothing left to do.
_FINISHED_RUN = ("done", "early-stopped")


@dataclass(frozen=True)
class Output:
    """A file or folder a step writes, with the test that says it is complete."""

    kind: str
    path: Path

    def complete(self) -> bool:
        p = self.path
        if self.kind == "store":
            return (p / "zarr.json").is_file()
        if self.kind == "run":
            try:
                return json.loads((p / "config.json").read_text()).get("status") in _FINISHED_RUN
            except (OSError, ValueError):
                return False
        if self.kind == "dir":
            return p.is_dir() and any(p.iterdir())
        return p.is_file() and p.stat().st_size > 0


@dataclass(frozen=True)
class Step:
    """One ``wam`` command of a target: its words, the outputs it writes and how it is run."""

    name: str
    argv: tuple[str, ...]
    outputs: tuple[Output, ...] = ()
    stdout: Path | None = None
    restart: bool = False

    @property
    def command(self) -> str:
        """The plain shell command line."""
        return shlex.join(self.argv)

    def invokes(self, words: tuple[str, ...]) -> bool:
        """Whether the command is the subcommand ``words`` (``("plan", "evaluate")``)."""
        return self.argv[1 : 1 + len(words)] == tuple(words)


@dataclass(frozen=True)
class Target:
    name: str
    help: str
    steps: tuple[Step, ...]


@dataclass(frozen=True)
class Spec:
    """Every target with its variables resolved, the work folder and the time-budget flags."""

    work: Path
    variables: dict[str, str]
    targets: dict[str, Target]
    budget_flags: dict[tuple[str, ...], str]

    def target(self, name: str) -> Target:
        if name not in self.targets:
            raise InputError(f"unknown reproduce target {name!r}; known: {', '.join(self.targets)}")
        return self.targets[name]


def _format(text: str, values: dict[str, str], where: str) -> str:
    try:
        return str(text).format(**values)
    except (KeyError, IndexError, ValueError) as err:
        raise InputError(f"{TARGETS_FILE.name}: {where}: cannot fill {text!r} ({err})") from err


def _resolve_variables(defaults: dict[str, Any], overrides: dict[str, str], work: Path) -> dict[str, str]:
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise InputError(f"unknown reproduce variable(s) {', '.join(unknown)}; known: {', '.join(defaults)}")
    values = {k: str(v) for k, v in defaults.items()} | dict(overrides)
    if values.get("workers") == "auto":
        values["workers"] = str(max(1, (os.cpu_count() or 2) - 1))
    values["work"] = str(work)
    return values


def _expand(name: str, body: dict[str, Any], values: dict[str, str]) -> list[Step]:
    loops = body.get("for") or {}
    keys = list(loops)
    lists = [[_format(v, values, name) for v in loops[k]] for k in keys]
    combos = zip(*lists, strict=True) if body.get("zip") else itertools.product(*lists)
    steps = []
    for combo in combos if keys else [()]:
        local = values | dict(zip(keys, combo, strict=True))
        step_name = _format(name, local, name)
        # A word that fills to nothing is dropped: an empty variable leaves out an optional flag.
        words = (_format(word, local, step_name) for word in shlex.split(str(body["run"])))
        argv = tuple(w for w in words if w)
        if argv[:1] != ("wam",):
            raise InputError(f"{TARGETS_FILE.name}: step {step_name}: a step runs one `wam ...` command")
        outputs = []
        for kind, paths in (body.get("outputs") or {}).items():
            if kind not in OUTPUT_KINDS:
                raise InputError(f"{TARGETS_FILE.name}: step {step_name}: output kind {kind!r} is not one of "
                                 f"{', '.join(OUTPUT_KINDS)}")
            for path in [paths] if isinstance(paths, str) else paths:
                outputs.append(Output(kind, Path(_format(path, local, step_name))))
        stdout = Path(_format(body["stdout"], local, step_name)) if body.get("stdout") else None
        steps.append(Step(step_name, argv, tuple(outputs), stdout, bool(body.get("restart", False))))
    return steps


def load_spec(*, work: str | os.PathLike = "runs/reproduce", overrides: dict[str, str] | None = None,
              path: str | os.PathLike = TARGETS_FILE) -> Spec:
    """Read the targets file; ``overrides`` replace variable defaults (``{"epochs": "3"}``)."""
    raw = yaml.safe_load(Path(path).read_text())
    values = _resolve_variables(raw.get("variables") or {}, dict(overrides or {}), Path(work))
    steps: dict[str, Step] = {}
    for name, body in raw["steps"].items():
        for step in _expand(name, body, values):
            if step.name in steps:
                raise InputError(f"{Path(path).name}: step {step.name} is declared twice")
            steps[step.name] = step
    targets = {}
    for tname, body in raw["targets"].items():
        chosen: list[Step] = []
        for pattern in body["steps"]:
            pattern = _format(pattern, values, tname)
            matched = [s for n, s in steps.items() if fnmatch.fnmatchcase(n, pattern)]
            if not matched:
                raise InputError(f"{Path(path).name}: target {tname}: no step matches {pattern!r}")
            chosen += [s for s in matched if s not in chosen]
        targets[tname] = Target(tname, str(body.get("help", "")), tuple(chosen))
    flags = {tuple(k.split()): str(v) for k, v in (raw.get("budget_flags") or {}).items()}
    return Spec(Path(work), values, targets, flags)
