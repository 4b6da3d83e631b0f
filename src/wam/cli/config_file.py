"""``--config FILE.yaml`` for a subcommand: any of its options in a file, the command line overriding it.

The file is a YAML mapping from option names (``batch-size`` or ``batch_size``) to values. An option
given on the command line wins over the file, the file over the parser's default. Unknown keys, values
outside an option's choices and required options given nowhere are one-line errors naming the file.

Use: ``add_config_option(parser)`` at the end of ``add_arguments``, ``resolve_config(args)`` first in
``run``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_config_option", "resolve_config"]


class _Unset:
    """Marks an option the command line did not give (so the file or the default applies)."""

    def __repr__(self) -> str:
        return "<unset>"


UNSET = _Unset()
_SKIP = ("help", "config")


def add_config_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--config FILE.yaml`` to ``parser`` (call after every other option is added)."""
    actions = {a.dest: a for a in parser._actions if a.dest not in _SKIP and a.option_strings}
    spec = {dest: (a.default, a.required, a.choices, a.type, a.option_strings[0])
            for dest, a in actions.items()}
    for a in actions.values():
        a.default, a.required = UNSET, False
    parser.add_argument("--config", metavar="FILE.yaml", default=None,
                        help="read any of these options from a YAML file (the command line overrides it)")
    parser.set_defaults(_config_spec=spec)


def resolve_config(args: argparse.Namespace) -> argparse.Namespace:
    """Fill the options the command line left unset from ``args.config`` and the defaults, in place."""
    from wam.errors import InputError

    spec: dict[str, tuple] = getattr(args, "_config_spec", {})
    values: dict[str, Any] = {}
    source = args.config
    if source:
        import yaml

        path = Path(source)
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except OSError as err:
            raise InputError(f"{path}: cannot read the config file ({err.strerror or err})") from None
        except yaml.YAMLError as err:
            raise InputError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from None
        if not isinstance(loaded, dict):
            raise InputError(f"{path}: a config file is a mapping of option names to values")
        for key, value in loaded.items():
            dest = str(key).lstrip("-").replace("-", "_")
            if dest not in spec:
                raise InputError(f"{path}: unknown option {key!r} (options: "
                                 f"{', '.join(sorted(o for *_, o in spec.values()))})")
            values[dest] = value
    for dest, (default, required, choices, kind, flag) in spec.items():
        if getattr(args, dest) is not UNSET:
            continue
        if dest in values:
            value = values[dest]
            if isinstance(value, str) and callable(kind):
                try:
                    value = kind(value)
                except (TypeError, ValueError):
                    raise InputError(f"{source}: {flag}: invalid value {value!r}") from None
            if choices is not None and value not in choices:
                raise InputError(f"{source}: {flag} must be one of {', '.join(map(str, choices))}, "
                                 f"got {value!r}")
        elif required:
            raise InputError(f"{flag} is required (on the command line or in a --config file)")
        else:
            value = default
        setattr(args, dest, value)
    return args
