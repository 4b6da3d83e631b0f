"""Command-line options built from typed config dataclasses, and the flags every command shares.

A setting is written once, as a field of its config dataclass (its type, its default, its help in the
class docstring's ``Attributes:`` section or in ``field(metadata={"help": ...})``); the flags are
built from it, so a default never appears twice, and ``--help`` shows it. The dataclass checks its
values in ``__post_init__`` (with :func:`wam.errors.check_range` and friends), so a bad value is
refused in one line whether it came from the command line, a saved ``config.json`` or Python.

A subcommand module uses it like this::

    from wam.cli import options

    def add_arguments(parser):
        parser.add_argument("--out", required=True, help="store directory (resumed when it exists)")
        options.add_config(parser, GenerateConfig, exclude=("roi",))   # one flag per field
        options.add_roi(parser)                                       # --roi 5|10|60 (metres)
        options.add_device(parser)                                    # --device, default auto
        options.add_progress(parser)                                  # -q/--quiet, --no-progress

    def run(args):
        config = options.config_from_args(GenerateConfig, args, roi=options.roi_name(args.roi))
        generate(args.out, config, progress=options.progress(args))

Field metadata understood by :func:`add_config`: ``help`` (else the docstring), ``flag`` (another
flag name, e.g. ``"--patience"`` for ``early_stop_patience``), ``choices``, ``metavar``, and
``cli=False`` to leave a field out. Fields of type bool become ``--x/--no-x``; ``X | None`` takes an
``X`` and defaults to None; fields of other than scalar types are left out.

The shared vocabulary (one meaning per flag in every subcommand):

- ``--roi SIDE_M``: the ROI side in metres, 5 (roi5, 25 cells), 10 (roi10, 50 cells) or 60
  (global60, the world-fixed 300-cell workspace).
- ``--device``: auto (CUDA when available, else the CPU), cpu, cuda or cuda:N; default auto.
- ``--seed``: on every command that draws random numbers; default 0.
- ``--time-budget-s``: wall seconds after which a long job stops resumably.
- ``-q/--quiet``: print nothing but errors (and output asked for, such as ``--json``).
- ``--no-progress``: no progress lines (results are still printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import types
import typing
from typing import Any

from wam.errors import check_device

__all__ = [
    "ROI_SIDES_M",
    "HelpFormatter",
    "Parser",
    "add_config",
    "add_device",
    "add_progress",
    "add_quiet",
    "add_roi",
    "add_seed",
    "add_time_budget",
    "config_from_args",
    "count",
    "field_help",
    "fraction",
    "positive",
    "progress",
    "roi_cells",
    "roi_name",
    "warp_device",
]

# ROI side in metres -> the preset of wam.geometry.roi.
ROI_SIDES_M: dict[int, str] = {5: "roi5", 10: "roi10", 60: "global60"}

DEVICE_HELP = "device: auto (CUDA when available, else the CPU), cpu, cuda or cuda:N"
SEED_HELP = "seed of every random draw (the same seed gives the same bytes)"
TIME_BUDGET_HELP = "wall seconds after which the job stops resumably (rerun the command to continue)"

# Help of config fields that are shared flags: the same words in every subcommand.
_SHARED_HELP = {"device": DEVICE_HELP, "seed": SEED_HELP, "time_budget_s": TIME_BUDGET_HELP}


# First words of help texts that keep their capital.
_PROPER_NAMES = ("Adam", "Newton", "Warp", "Global", "MinSlope")


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (``wam train: error: ... (see --help)``)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Shows each option's default (unless it is None or False) after its help text."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("%(default)" in text or default is None or default is False or default == argparse.SUPPRESS
                or not action.option_strings
                or isinstance(action, (argparse._HelpAction, argparse._VersionAction))):
            return text
        return f"{text} (default: %(default)s)"


def _docstring_help(cls: type) -> dict[str, str]:
    """``{field: text}`` from the ``Attributes:`` section of a Google-style class docstring."""
    doc = cls.__doc__ or ""
    out: dict[str, str] = {}
    lines = doc.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:")
    except StopIteration:
        return out
    indent = None
    name = None
    for line in lines[start + 1:]:
        if not line.strip():
            continue
        width = len(line) - len(line.lstrip())
        if indent is None:
            indent = width
        if width < indent:
            break
        m = re.match(r"\s*(\w+)(?:\s*\([^)]*\))?:\s*(.*)", line) if width == indent else None
        if m:
            name = m.group(1)
            out[name] = m.group(2).strip()
        elif name is not None:
            out[name] += " " + line.strip()
    return out


def field_help(cls: type, name: str) -> str:
    """The help text of field ``name`` of dataclass ``cls`` (metadata ``help``, else the docstring)."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    text = f.metadata.get("help") or _SHARED_HELP.get(name) or _docstring_help(cls).get(name, "")
    # Sphinx markup reads badly in a terminal; option help starts in lower case like argparse's own.
    text = re.sub(r"``([^`]*)``", r"\1", text).rstrip(".")
    word = text.split(" ", 1)[0]
    if len(word) > 1 and word[0].isupper() and word[1:].islower() and word not in _PROPER_NAMES:
        text = text[0].lower() + text[1:]
    return text


def _scalar(tp) -> tuple[type | None, tuple | None, bool]:
    """``(type, choices, optional)`` of an annotation, or ``(None, None, False)`` when not scalar."""
    optional = False
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        if len(args) != 1:
            return None, None, False
        tp = args[0]
        origin = typing.get_origin(tp)
    if origin is typing.Literal:
        values = typing.get_args(tp)
        return type(values[0]), tuple(values), optional
    if tp in (int, float, str, bool):
        return tp, None, optional
    return None, None, False


def add_config(parser: argparse.ArgumentParser, cls: type, *, exclude: tuple[str, ...] = (),
               required: tuple[str, ...] = (), types: dict[str, Any] | None = None,
               flags: dict[str, str] | None = None, group: str | None = None) -> list[str]:
    """Add one flag per scalar field of dataclass ``cls``; returns the field names added.

    Args:
        parser: The subcommand's parser.
        cls: A dataclass; its fields' defaults become the flags' defaults.
        exclude: Fields left out (filled by the command itself).
        required: Fields that must be given on the command line even though they have a default.
        types: Argument types that check a field's value at parse time (:func:`count`,
            :func:`fraction`), for dataclasses that do not check it themselves.
        flags: Flag names other than ``--field-name`` (``{"total_steps": "--steps"}``), for
            dataclasses whose fields do not say it in their metadata.
        group: Title of an argument group to put them in (None: the parser's options).
    """
    target = parser.add_argument_group(group) if group else parser
    hints = typing.get_type_hints(cls)
    added = []
    for f in dataclasses.fields(cls):
        if f.name in exclude or not f.init or f.metadata.get("cli", True) is False:
            continue
        tp, choices, _optional = _scalar(hints[f.name])
        if tp is None:
            continue
        choices = f.metadata.get("choices", choices)
        flag = (flags or {}).get(f.name) or f.metadata.get("flag", "--" + f.name.replace("_", "-"))
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = None
        must = f.name in required or (f.default is dataclasses.MISSING
                                      and f.default_factory is dataclasses.MISSING)
        kwargs: dict[str, Any] = {"dest": f.name, "help": field_help(cls, f.name).replace("%", "%%")}
        if tp is bool:
            kwargs.update(action=argparse.BooleanOptionalAction, default=default)
        else:
            check = (types or {}).get(f.name) or (_device if f.name == "device" else tp)
            kwargs.update(type=check, default=default, required=must)
            if choices is not None:
                kwargs["choices"] = list(choices)
            if choices is None:
                kwargs["metavar"] = f.metadata.get("metavar", flag.lstrip("-").replace("-", "_").upper())
        if must and tp is not bool:
            kwargs.pop("default")
        target.add_argument(flag, **kwargs)
        added.append(f.name)
    return added


def config_from_args(cls: type, args: argparse.Namespace, **values: Any):
    """An instance of ``cls`` from the flags :func:`add_config` added, with ``values`` on top.

    Fields without a flag keep their defaults; the dataclass's ``__post_init__`` checks the result.
    """
    given = vars(args)
    kwargs = {f.name: given[f.name] for f in dataclasses.fields(cls) if f.init and f.name in given}
    kwargs.update(values)
    return cls(**kwargs)


def count(low: int = 1):
    """An argparse type: an integer ``>= low`` (``--episodes``, ``--batch-size``, ``--workers``)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    parse.__name__ = "count"  # argparse names the type in its message
    return parse


def fraction(text: str) -> float:
    """An argparse type: a number in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must lie in [0, 1], got {text}")
    return value


def positive(text: str) -> float:
    """An argparse type: a finite number > 0 (a length, a rate)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _device(text: str) -> str:
    try:
        check_device("--device", text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be auto, cpu, cuda, cuda:N or mps; got {text!r}") from None
    return text.strip()


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {text}")
    return value


def add_device(parser: argparse.ArgumentParser, *, help: str = DEVICE_HELP) -> None:
    """``--device`` (default auto)."""
    parser.add_argument("--device", type=_device, default="auto", help=help)


def warp_device(name: str) -> str:
    """A Warp device for ``--device``: ``auto`` is the first CUDA device when Warp sees one, else cpu."""
    if name != "auto":
        return name
    import warp as wp

    return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"


def add_scheduler(parser: argparse.ArgumentParser, *, tasks: str = "episodes") -> None:
    """``--scheduler ADDRESS|local[:N]`` (default: none, run here); ``tasks`` names what runs as tasks."""
    parser.add_argument("--scheduler", metavar="ADDRESS|local[:N]", default=None,
                        help=f"run the {tasks} as tasks on a Dask cluster: a scheduler address "
                             "(tcp://host:8786) or local[:N] for N local worker processes; the store is "
                             "identical")


def add_seed(parser: argparse.ArgumentParser, *, help: str = SEED_HELP) -> None:
    """``--seed`` (default 0)."""
    parser.add_argument("--seed", type=int, default=0, help=help)


def add_time_budget(parser: argparse.ArgumentParser, *, help: str = TIME_BUDGET_HELP) -> None:
    """``--time-budget-s`` (default: none)."""
    parser.add_argument("--time-budget-s", dest="time_budget_s", type=_seconds, default=None,
                        metavar="S", help=help)


def add_quiet(parser: argparse.ArgumentParser, *, help: str | None = None) -> None:
    """``-q/--quiet``: print nothing but errors (``help`` says what else a command keeps)."""
    parser.add_argument("-q", "--quiet", action="store_true",
                        help=help or "print nothing but errors (no progress, no summary)")


def add_progress(parser: argparse.ArgumentParser, *, quiet_help: str | None = None) -> None:
    """``-q/--quiet`` and ``--no-progress``."""
    add_quiet(parser, help=quiet_help)
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress (a bar on a terminal, else a line every 30 s with rate and ETA)")


def progress(args: argparse.Namespace) -> bool:
    """Whether a command shows progress: unless ``--quiet`` or ``--no-progress``."""
    return not (getattr(args, "quiet", False) or getattr(args, "no_progress", False))


def add_roi(parser: argparse.ArgumentParser, *, sides_m: tuple[int, ...] = (5, 10, 60), default: int = 10,
            help: str | None = None) -> None:
    """``--roi SIDE_M``: the ROI side in metres, one of ``sides_m``."""
    names = {5: "roi5, 25 cells", 10: "roi10, 50 cells", 60: "global60, the world-fixed 300-cell workspace"}
    text = help or "ROI side in metres: " + ", ".join(f"{s} ({names[s]})" for s in sides_m)
    parser.add_argument("--roi", type=int, choices=list(sides_m), default=default, metavar="SIDE_M",
                        help=text)


def roi_name(side_m: int) -> str:
    """The ROI preset (``roi10``) of a side in metres."""
    return ROI_SIDES_M[int(side_m)]


def roi_cells(side_m: int) -> int:
    """Cells along each side of the ROI preset of a side in metres (25, 50 or 300)."""
    from wam.geometry.roi import roi_spec

    return int(roi_spec(roi_name(side_m)).cells)
