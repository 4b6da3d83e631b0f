"""Progress of long jobs, the same way in every command.

:func:`progress_bar` takes tqdm's arguments (so a call site reads like tqdm) and shows:

- on a terminal, a tqdm bar;
- otherwise (a log file, a pipe, a batch job), one line on stderr every ``interval_s`` seconds
  (default 30, or ``$WAM_PROGRESS_INTERVAL_S``) with the count, the rate and the ETA, and a last
  line when a job that printed any ends;
- nothing on a process whose ``$RANK`` is not 0 (multi-process training prints on rank 0 only), or
  with ``disable=True`` (what ``--no-progress`` and ``--quiet`` pass).

``disable=None`` means "show it" (as a bar or as lines); tqdm's own None meant "only on a terminal".
Update it per unit of work that a user counts (a scoop, a step, an event).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any, TextIO

__all__ = ["Progress", "format_seconds", "main_process", "progress_bar"]


def main_process() -> bool:
    """Whether this process prints: not a rank > 0 of a multi-process run (``$RANK``, torchrun's)."""
    return os.environ.get("RANK", "0").strip() in ("", "0")


def format_seconds(seconds: float) -> str:
    """``1h02m03s``, ``2m03s`` or ``3s``."""
    s = max(0, round(seconds))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s" if m else f"{s}s"


class Progress:
    """Counts work done and prints it as lines (see the module docstring); tqdm's update/close API."""

    def __init__(self, iterable: Iterable | None = None, *, total: float | None = None, desc: str = "",
                 unit: str = "it", interval_s: float | None = None, stream: TextIO | None = None):
        self.iterable = iterable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)
        self.total = total
        self.desc = desc
        self.unit = unit
        self.n = 0
        env = os.environ.get("WAM_PROGRESS_INTERVAL_S")
        self.interval_s = float(interval_s if interval_s is not None else env or 30.0)
        self.stream = stream
        self.postfix = ""
        self._t0 = time.monotonic()
        self._last = self._t0
        self._printed = False
        self._closed = False

    def __iter__(self) -> Iterator:
        for item in self.iterable or ():
            yield item
            self.update(1)
        self.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, n: float = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self._last >= self.interval_s:
            self._last = now
            self._print(now)

    def set_postfix(self, ordered_dict: dict | None = None, refresh: bool = True, **values: Any) -> None:
        values = {**(ordered_dict or {}), **values}
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        self.desc = desc or ""

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._printed:
            elapsed = time.monotonic() - self._t0
            self._write(f"{self.desc + ': ' if self.desc else ''}done, {self._count()} in "
                        f"{format_seconds(elapsed)} ({self._rate(elapsed)})")

    def _count(self) -> str:
        n = f"{self.n:g}"
        return f"{n}/{self.total:g} {self.unit}" if self.total else f"{n} {self.unit}"

    def _rate(self, elapsed: float) -> str:
        rate = self.n / elapsed if elapsed > 0 else 0.0
        return f"{rate:.3g} {self.unit}/s" if rate >= 1 or rate == 0 else f"{1 / rate:.3g} s/{self.unit}"

    def _print(self, now: float) -> None:
        elapsed = now - self._t0
        parts = [self._count()]
        if self.total:
            parts[0] += f" ({100 * self.n / self.total:.0f}%)"
        parts.append(self._rate(elapsed))
        if self.total and self.n > 0:
            eta = elapsed * max(self.total - self.n, 0) / self.n
            parts.append(f"ETA {format_seconds(eta)}")
        if self.postfix:
            parts.append(self.postfix)
        self._write(f"{self.desc + ': ' if self.desc else ''}{', '.join(parts)}")

    def _write(self, line: str) -> None:
        stream = self.stream or sys.stderr
        print(line, file=stream, flush=True)
        self._printed = True


class _Off(Progress):
    """Counts, prints nothing."""

    def _write(self, line: str) -> None:
        pass


def progress_bar(iterable: Iterable | None = None, *, total: float | None = None, desc: str = "",
                 unit: str = "it", disable: bool | None = None, interval_s: float | None = None,
                 stream: TextIO | None = None, **bar_options: Any):
    """A tqdm bar on a terminal, else a :class:`Progress` printing a line every ``interval_s``.

    Args:
        iterable: Wrapped like ``tqdm(iterable)``.
        total: Units of the whole job (settable later as ``bar.total``).
        desc: What is counted, first on each line (``minslope``, ``epoch 3/100``).
        unit: The unit counted (``scoop``, ``step``).
        disable: True: nothing (``--no-progress``); None or False: shown.
        interval_s: Seconds between lines when not on a terminal.
        stream: Where to write (default stderr).
        bar_options: Further tqdm options (``leave``, ``dynamic_ncols``), used on a terminal only.
    """
    out = stream or sys.stderr
    if disable or not main_process():
        return _Off(iterable, total=total, desc=desc, unit=unit, stream=out)
    if getattr(out, "isatty", lambda: False)():
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, file=out, **bar_options)
    return Progress(iterable, total=total, desc=desc, unit=unit, interval_s=interval_s, stream=out)
