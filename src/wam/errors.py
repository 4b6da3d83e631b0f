"""Errors that wam reports to a user: each names the file (or topic, or sample) and the problem.

The rule: anything a user can fix (a bad option, a corrupt or missing file, a store of the wrong kind)
raises an :class:`InputError` or another :class:`WamError` with one line that names the source and
the problem; the command line prints it without a traceback. Anything else is a bug and raises a plain
exception, whose traceback is the report.

The ``check_*`` helpers are what config dataclasses call in ``__post_init__``: each raises an
:class:`InputError` whose message names the option as a user types it (``--batch-size``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable

__all__ = [
    "InputError",
    "StoreError",
    "WamError",
    "check_choice",
    "check_device",
    "check_range",
]


class WamError(Exception):
    """Base class of every error wam reports to a user as one clear line (the CLI prints it, no trace)."""


class InputError(WamError, ValueError):
    """Bad input: a corrupt file, NaN heights, a wrong shape, a missing topic, a bad option. Names it."""


class StoreError(WamError):
    """A sample store that cannot be opened, written or resumed. Names the store path."""


# torch and Warp device names: "auto" (CUDA when available), "cpu", "cuda", "cuda:N", "mps".
_DEVICE = re.compile(r"auto|cpu|cuda(:\d+)?|mps")


def _flag(name: str) -> str:
    return name if name.startswith("-") else "--" + name.replace("_", "-")


def check_range(name: str, value, *, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False, optional: bool = False) -> None:
    """Raise :class:`InputError` unless ``low <= value <= high`` (``<`` where open) and finite.

    ``name`` is the field (``batch_size``) or the flag (``--batch-size``); the message uses the flag.
    ``optional`` lets None through.
    """
    if value is None and optional:
        return
    flag = _flag(name)
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{flag} must be a number, got {value!r}") from None
    bad = not math.isfinite(number)
    if low is not None:
        bad |= number <= low if low_open else number < low
    if high is not None:
        bad |= number >= high if high_open else number > high
    if bad:
        lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
        hi = "" if high is None else f"{'<' if high_open else '<='} {high:g}"
        need = " and ".join(s for s in (lo, hi) if s) or "finite"
        raise InputError(f"{flag} must be {need}, got {value!r}")


def check_choice(name: str, value, choices: Iterable) -> None:
    """Raise :class:`InputError` unless ``value`` is one of ``choices``."""
    options = list(choices)
    if value not in options:
        raise InputError(f"{_flag(name)} must be one of {', '.join(map(str, options))}; got {value!r}")


def check_device(name: str, value) -> None:
    """Raise :class:`InputError` unless ``value`` names a device: auto, cpu, cuda, cuda:N or mps.

    Only the spelling is checked here; whether CUDA is present is checked where the device is opened.
    """
    if not isinstance(value, str) or not _DEVICE.fullmatch(value.strip()):
        raise InputError(f"{_flag(name)} must be auto, cpu, cuda, cuda:N or mps; got {value!r}")
