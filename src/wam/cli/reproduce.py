"""``wam reproduce TARGET``: run the plain ``wam`` commands behind a published result, resumably."""

from __future__ import annotations

import argparse
import sys

from wam.cli import options
from wam.reproduce.spec import load_spec

__all__ = ["COMMAND", "DESCRIPTION", "HELP", "add_arguments", "run"]

COMMAND = "reproduce"
HELP = "run the wam commands behind a table or a cross-domain row (resumable, time-boxed)"
DESCRIPTION = (
    "Run the plain wam commands behind a published result, one step after another. A step whose "
    "outputs are complete is skipped, so running the same command again continues where the last "
    "run stopped; --time-budget-s ends the run in time and exits 3 when steps are left. "
    "--dry-run prints the commands instead; the steps and their flags are declared in "
    "wam/reproduce/targets.yaml (docs/reproduce.md lists them)."
)


def _epilog() -> str:
    spec = load_spec()
    width = max(len(n) for n in spec.targets)
    return "targets:\n" + "\n".join(f"  {t.name:<{width}}  {t.help}" for t in spec.targets.values())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _epilog()
    parser.add_argument("target", nargs="?", metavar="TARGET", help="what to reproduce (see the list below)")
    parser.add_argument("--work", default="runs/reproduce",
                        help="folder of every store, run, table and log")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="overrides",
                        help="override a variable of the targets file, e.g. --set epochs=3 (repeatable)")
    options.add_time_budget(parser, help="wall-clock seconds for this run; exit 3 if steps are left "
                            "(default: no limit)")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the target's commands (done steps commented out) and run nothing")
    parser.add_argument("--list", action="store_true",
                        help="list the targets with their steps done in --work, and the variables")
    parser.add_argument("--markdown", action="store_true",
                        help="print every target's commands as the Markdown of docs/reproduce.md")
    options.add_quiet(parser, help="one line per step; the commands' own output goes to the logs only")


def _leaf_commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> set[tuple[str, ...]]:
    leaves: set[tuple[str, ...]] = set()
    groups = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not groups:
        return {prefix}
    for action in groups:
        for name, sub in action.choices.items():
            leaves |= _leaf_commands(sub, (*prefix, name))
    return leaves


def _overrides(pairs: list[str]) -> dict[str, str]:
    from wam.errors import InputError

    out = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise InputError(f"--set {pair!r}: expected NAME=VALUE")
        out[name.strip()] = value.strip()
    return out


def run(args: argparse.Namespace) -> int:
    from wam.cli.main import build_parser
    from wam.errors import InputError
    from wam.reproduce.markdown import DOCS_WORKERS, render_commands
    from wam.reproduce.runner import MORE_TO_DO, run_target, step_done

    overrides = _overrides(args.overrides)
    if args.markdown:
        print(render_commands(load_spec(overrides={"workers": DOCS_WORKERS, **overrides})), end="")
        return 0
    spec = load_spec(work=args.work, overrides=overrides)
    leaves = _leaf_commands(build_parser())

    def available(step) -> bool:
        return any(step.invokes(words) for words in leaves)

    if args.list:
        width = max(len(n) for n in spec.targets)
        for t in spec.targets.values():
            done = sum(step_done(spec, s) for s in t.steps)
            missing = next((s for s in t.steps if not available(s)), None)
            note = f"  (needs `{' '.join(missing.argv[:3])}`)" if missing else ""
            print(f"{t.name:<{width}}  {done}/{len(t.steps)} steps done  {t.help}{note}")
        print("variables (--set NAME=VALUE): "
              + ", ".join(f"{k}={v}" for k, v in spec.variables.items() if k != "work"))
        return 0
    if args.target is None:
        raise InputError("name a target (wam reproduce --list shows them)")
    target = spec.target(args.target)
    if args.dry_run:
        for step in target.steps:
            print(("# done: " if step_done(spec, step) else "") + step.command)
        return 0
    report = run_target(spec, target, time_budget_s=args.time_budget_s, available=available,
                        echo=None if args.quiet else sys.stdout)
    if not report.complete:
        print(f"reproduce {target.name}: {len(report.left)} step(s) left ({report.left[0]} next); "
              "run the same command again to continue")
        return MORE_TO_DO
    print(f"reproduce {target.name}: complete ({len(report.ran)} run, {len(report.skipped)} already done); "
          f"logs in {spec.work / 'logs'}")
    return 0
