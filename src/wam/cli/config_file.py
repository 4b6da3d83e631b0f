"""``--config FILE.yaml`` for a subcommand: any of its options in a file, the command line overriding it.

The file is a YAML mapping from option names (``batch-size`` or ``batch_size``; ``no-balance: true``
for a ``--balance/--no-balance`` flag) to values. An option given on the command line wins over the
file, the file over the parser's default. Unknown keys, values outside an option's choices and
required options given nowhere are one-line errors naming the file.

The parser keeps its defaults (so ``--help`` shows them) and its required options (refused as usual
when there is no ``--config``); each option's action records, when the command line gives it, that it
was given, and only the others take the file's value.

Use: ``add_config_option(parser)`` at the end of ``add_arguments``, ``resolve_config(args)`` first in
``run``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_config_option", "resolve_config"]

_SKIP = ("help", "config")
_GIVEN = "_config_given"


def _recording(action: argparse.Action) -> None:
    """Make ``action`` note its dest in the namespace's set of options the command line gave."""
    base = type(action)

    class Given(base):
        def __call__(self, parser, namespace, values, option_string=None):
            super().__call__(parser, namespace, values, option_string)
            given = getattr(namespace, _GIVEN, None)
            if given is None:
                given = set()
                setattr(namespace, _GIVEN, given)
            given.add(self.dest)

    Given.__name__ = base.__name__
    action.__class__ = Given


def _defer_required(parser: argparse.ArgumentParser, required: list[argparse.Action]) -> None:
    """With ``--config`` on the command line, a required option may come from the file instead
    (:func:`resolve_config` checks it is given somewhere); without it, argparse refuses it as usual."""
    parse = parser.parse_known_args

    def parse_known_args(args=None, namespace=None):
        words = list(args) if args is not None else []
        if not any(w == "--config" or w.startswith("--config=") for w in words):
            return parse(args, namespace)
        for a in required:
            a.required = False
        try:
            return parse(args, namespace)
        finally:
            for a in required:
                a.required = True

    parser.parse_known_args = parse_known_args


def add_config_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--config FILE.yaml`` to ``parser`` (call after every other option is added)."""
    actions = [a for a in parser._actions if a.dest not in _SKIP and a.option_strings]
    names: dict[str, tuple[argparse.Action, bool]] = {}  # option name -> (action, negated)
    for a in actions:
        for flag in a.option_strings:
            if flag.startswith("--"):
                negated = isinstance(a, argparse.BooleanOptionalAction) and flag.startswith("--no-")
                names[flag[2:].replace("-", "_")] = (a, negated)
        names.setdefault(a.dest, (a, False))
        _recording(a)
    required = [a for a in actions if a.required]
    _defer_required(parser, required)
    parser.add_argument("--config", metavar="FILE.yaml", default=None,
                        help="read any of these options from a YAML file (the command line overrides it)")
    parser.set_defaults(_config_names=names, _config_required=required)


def _load(source: str) -> dict:
    import yaml

    from wam.errors import InputError

    path = Path(source)
    try:
        loaded = yaml.safe_load(path.read_text()) or {}
    except OSError as err:
        raise InputError(f"{path}: cannot read the config file ({err.strerror or err})") from None
    except yaml.YAMLError as err:
        raise InputError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from None
    if not isinstance(loaded, dict):
        raise InputError(f"{path}: a config file is a mapping of option names to values")
    return loaded


def resolve_config(args: argparse.Namespace) -> argparse.Namespace:
    """Fill the options the command line did not give from ``args.config``, in place."""
    from wam.errors import InputError

    names: dict[str, tuple[argparse.Action, bool]] = getattr(args, "_config_names", {})
    given: set[str] = getattr(args, _GIVEN, None) or set()
    source = args.config
    from_file: set[str] = set()
    for key, value in (_load(source) if source else {}).items():
        name = str(key).lstrip("-").replace("-", "_")
        if name not in names:
            flags = sorted({a.option_strings[-1] if n else a.option_strings[0] for a, n in names.values()})
            raise InputError(f"{source}: unknown option {key!r} (options: {', '.join(flags)})")
        action, negated = names[name]
        flag = action.option_strings[0]
        if isinstance(value, str) and callable(action.type):
            try:
                value = action.type(value)
            except (TypeError, ValueError, argparse.ArgumentTypeError):
                raise InputError(f"{source}: {flag}: invalid value {value!r}") from None
        if action.choices is not None and value not in action.choices:
            raise InputError(f"{source}: {flag} must be one of {', '.join(map(str, action.choices))}, "
                             f"got {value!r}")
        if action.nargs == 0 or isinstance(action, argparse.BooleanOptionalAction):
            if not isinstance(value, bool):
                raise InputError(f"{source}: {key}: expected true or false, got {value!r}")
            if negated:
                value = not value
        from_file.add(action.dest)
        if action.dest not in given:
            setattr(args, action.dest, value)
    for action in getattr(args, "_config_required", []):
        if action.dest not in given and action.dest not in from_file:
            raise InputError(f"{action.option_strings[0]} is required (on the command line or in a "
                             "--config file)")
    return args
