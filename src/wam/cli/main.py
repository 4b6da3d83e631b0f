"""Entry point of the ``wam`` console script: discovers the subcommand modules of :mod:`wam.cli`.

It is also the one place where a failure a user can act on becomes one line on stderr
(``wam <command>: error: <what>: <why>``, exit 1) instead of a traceback: every :class:`WamError`,
every ``OSError`` (a read-only or missing directory, a full disk, the file-size limit, an ``--out``
that is a file), and the errors of the file readers wam uses (a truncated safetensors file, an
unpicklable ``optimizer.pt``). Usage errors are one line too (exit 2). A reader that closes the
output pipe early (``wam inspect --json | head``) ends the command silently (exit 141, as SIGPIPE
would). Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import pickle
import pkgutil
import signal
import sys
import zipfile
from collections.abc import Sequence

import wam
import wam.cli
from wam.cli.options import HelpFormatter, Parser
from wam.errors import WamError

__all__ = ["build_parser", "main"]

# Groups of subcommands (``wam generate minslope``): the one-line help of each group.
GROUPS: dict[str, str] = {
    "generate": "simulate scoops in a domain and write a sample store",
    "convert": "convert recorded or exported files of a domain into a sample store",
    "bench": "measure the speed of a stage and print the figure",
    "check": "run the physical credibility checks of the simulated domains",
    "plan": "train proposal models and policies, and evaluate closed-loop depletion",
    "import": "rebuild a sample store from an exported HDF5 file or Hugging Face folder",
}
# Order in which top-level commands are listed; unknown ones follow alphabetically.
ORDER = ("demo", "generate", "convert", "validate", "inspect", "models", "train", "evaluate", "table",
         "plan", "bench")


def _command_modules():
    for info in pkgutil.iter_modules(wam.cli.__path__):
        if info.name in ("main", "options", "progress") or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"wam.cli.{info.name}")
        if hasattr(module, "COMMAND"):
            yield module


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``wam`` parser; with ``argv``, only the subcommand it names gets its options.

    Building a subcommand's options may import its config dataclass (and numpy, numba); the others
    need their one-line help only.
    """
    words = [a for a in argv if not a.startswith("-")][:2] if argv is not None else None

    def wanted(command) -> bool:
        path = [command] if isinstance(command, str) else list(command)
        return words is None or words[: len(path)] == path

    parser = Parser(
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
            sub = top.add_parser(name, help=module.HELP, description=description,
                                 formatter_class=HelpFormatter)
            if wanted(module.COMMAND):
                module.add_arguments(sub)
            sub.set_defaults(_run=module.run, _prog=sub.prog)
        else:
            sub = top.add_parser(name, help=GROUPS.get(name, ""), description=GROUPS.get(name, ""),
                                 formatter_class=HelpFormatter)
            group_parsers[name] = sub.add_subparsers(dest=f"{name}_command", metavar="TARGET")
            sub.set_defaults(_group_parser=sub)
    for module in nested:
        group, name = module.COMMAND
        sub = group_parsers[group].add_parser(
            name, help=module.HELP, description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=HelpFormatter,
        )
        if wanted(module.COMMAND):
            module.add_arguments(sub)
        sub.set_defaults(_run=module.run, _prog=sub.prog)
    return parser


def _reader_errors() -> tuple[type[BaseException], ...]:
    """Exceptions of the file readers wam uses, raised on a damaged file (not on a bug in wam)."""
    errors: list[type[BaseException]] = [pickle.UnpicklingError, EOFError, zipfile.BadZipFile]
    try:
        from safetensors import SafetensorError

        errors.append(SafetensorError)
    except ImportError:  # safetensors is a dependency of the train extra only
        pass
    return tuple(errors)


def one_line(text: object, *, limit: int = 400) -> str:
    """``text`` on one line (inner newlines folded), at most ``limit`` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def describe_os_error(err: OSError, args: argparse.Namespace | None = None) -> str:
    """``path: cause`` of an ``OSError``; without a path in the error, the command's ``--out``."""
    cause = err.strerror or one_line(err) or type(err).__name__
    if err.errno == errno.EFBIG:
        cause += " (the file-size limit, ulimit -f)"
    paths = [str(p) for p in (err.filename, err.filename2) if p is not None]
    if paths:
        return ": ".join([*paths, cause])
    # The error does not say which file: name the outputs the command writes.
    outputs = [str(v) for k in ("out", "png", "report") if (v := getattr(args, k, None))]
    return f"{cause} (writing {', '.join(outputs)})" if outputs else cause


def _quiet_stdout() -> None:
    # The reader of our output went away (``wam inspect | head``): later writes, and the interpreter's
    # flush at exit, must not raise again.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout is not a real file (a test's capture)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    if hasattr(signal, "SIGXFSZ"):
        # Past ``ulimit -f`` the kernel would kill the process with SIGXFSZ (no message, a core dump);
        # ignored, the write fails with EFBIG, which is reported below like any other OSError.
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help, --version, or a usage error already printed in one line
        return int(done.code or 0)
    run = getattr(args, "_run", None)
    if run is None:
        (getattr(args, "_group_parser", None) or parser).print_help()
        return 0 if args.command is None else 2
    prog = getattr(args, "_prog", f"wam {args.command}")
    try:
        code = int(run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the try, not at the interpreter's exit
        return code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader stopped reading (``wam inspect --json | head``): not an error worth a line, as with
        # any Unix filter; the exit status is the shell's for SIGPIPE.
        _quiet_stdout()
        return 128 + 13
    except WamError as err:
        print(f"{prog}: error: {one_line(err)}", file=sys.stderr)
        return 1
    except OSError as err:
        print(f"{prog}: error: {one_line(describe_os_error(err, args))}", file=sys.stderr)
        return 1
    except _reader_errors() as err:
        print(f"{prog}: error: unreadable file ({type(err).__name__}: {one_line(err, limit=200)})",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
