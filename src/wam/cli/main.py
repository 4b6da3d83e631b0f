"""Entry point of the ``wam`` console script: discovers the subcommand modules of :mod:`wam.cli`."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

import wam
import wam.cli
from wam.errors import WamError

__all__ = ["build_parser", "main"]

# Groups of subcommands (``wam generate minslope``): the one-line help of each group.
GROUPS: dict[str, str] = {
    "generate": "simulate scoops in a domain and write a sample store",
    "convert": "convert recorded or exported files of a domain into a sample store",
    "bench": "measure the speed of a stage and print the figure",
    "plan": "train proposal models and policies, and evaluate closed-loop depletion",
    "import": "rebuild a sample store from an exported HDF5 file or Hugging Face folder",
}
# Order in which top-level commands are listed; unknown ones follow alphabetically.
ORDER = ("demo", "generate", "convert", "validate", "inspect", "models", "train", "evaluate", "table",
         "plan", "bench")


def _command_modules():
    for info in pkgutil.iter_modules(wam.cli.__path__):
        if info.name in ("main", "common") or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"wam.cli.{info.name}")
        if hasattr(module, "COMMAND"):
            yield module


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wam",
        description="wam: excavation world models. Generate and convert scoop datasets, train world "
        "models, and select scoops in closed loop.",
    )
    parser.add_argument("--version", action="version", version=f"wam {wam.__version__}")
    top = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = sorted(_command_modules(), key=lambda m: str(m.COMMAND))
    leaves = [m for m in modules if isinstance(m.COMMAND, str)]
    nested = [m for m in modules if not isinstance(m.COMMAND, str)]
    groups_used = sorted({m.COMMAND[0] for m in nested})
    names = [m.COMMAND for m in leaves] + groups_used
    rank = {n: i for i, n in enumerate(ORDER)}
    group_parsers: dict[str, argparse._SubParsersAction] = {}
    for name in sorted(names, key=lambda n: (rank.get(n, len(ORDER)), n)):
        module = next((m for m in leaves if m.COMMAND == name), None)
        if module is not None:
            description = getattr(module, "DESCRIPTION", module.HELP)
            sub = top.add_parser(name, help=module.HELP, description=description)
            module.add_arguments(sub)
            sub.set_defaults(_run=module.run)
        else:
            sub = top.add_parser(name, help=GROUPS.get(name, ""), description=GROUPS.get(name, ""))
            group_parsers[name] = sub.add_subparsers(dest=f"{name}_command", metavar="TARGET")
            sub.set_defaults(_group_parser=sub)
    for module in nested:
        group, name = module.COMMAND
        sub = group_parsers[group].add_parser(
            name, help=module.HELP, description=getattr(module, "DESCRIPTION", module.HELP)
        )
        module.add_arguments(sub)
        sub.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    run = getattr(args, "_run", None)
    if run is None:
        (getattr(args, "_group_parser", None) or parser).print_help()
        return 0 if args.command is None else 2
    try:
        return int(run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except WamError as err:
        print(f"wam {args.command}: error: {err}", file=sys.stderr)
        return 1




if __name__ == "__main__":
    sys.exit(main())
