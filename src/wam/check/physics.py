"""``wam check physics``: each domain's physical checks, run on small scenes, as one table.

A domain adds its rows by registering functions in a module of this package::

    from wam.check.physics import CheckRow, register

    @register("dem")
    def particle_conservation(size: str) -> list[CheckRow]:
        ...
        return [CheckRow("particle conservation", "dem", f"{lost} lost", "0 lost", lost == 0)]

``size`` is ``"small"`` (seconds to a minute per domain, run in CI) or ``"full"`` (the table of
docs/physics.md). Every module of :mod:`wam.check` other than this one is imported on first use, so
a new domain needs no change here.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from wam.errors import InputError

__all__ = ["SIZES", "CheckRow", "domains", "format_table", "register", "run_checks", "write_json"]

SIZES = ("small", "full")

CheckFunction = Callable[[str], Iterable["CheckRow"]]
_REGISTRY: dict[str, list[CheckFunction]] = {}
_LOADED = False


@dataclass(frozen=True)
class CheckRow:
    """One measured check.

    Attributes:
        check: What is checked (``"mass conservation"``).
        domain: The domain (``"minslope"``).
        case: The scene, material or spacing it was measured on.
        measured: The measured figure, with units.
        expected: The analytic or handbook answer and the tolerance.
        passed: Whether the measurement meets the expectation.
        value: The measured number behind ``measured`` (for the JSON), or None.
    """

    check: str
    domain: str
    case: str
    measured: str
    expected: str
    passed: bool
    value: float | None = None


def register(domain: str) -> Callable[[CheckFunction], CheckFunction]:
    """Decorator: add ``fn(size) -> rows`` to ``domain``'s checks (run in registration order)."""

    def add(fn: CheckFunction) -> CheckFunction:
        _REGISTRY.setdefault(domain, []).append(fn)
        return fn

    return add


def _load() -> None:
    global _LOADED
    if _LOADED:
        return
    import wam.check

    for info in sorted(pkgutil.iter_modules(wam.check.__path__), key=lambda m: m.name):
        if info.name != "physics" and not info.name.startswith("_"):
            importlib.import_module(f"wam.check.{info.name}")
    _LOADED = True


def domains() -> tuple[str, ...]:
    """The domains with registered checks."""
    _load()
    return tuple(_REGISTRY)


def run_checks(
    *,
    domain: str | Sequence[str] | None = None,
    size: str = "small",
    progress: Callable[[str], None] | None = None,
) -> list[CheckRow]:
    """Run the checks of ``domain`` (one name, several, or all) at ``size``; the rows in order."""
    if size not in SIZES:
        raise InputError(f"--size must be one of {', '.join(SIZES)}, got {size!r}")
    known = domains()
    wanted = known if domain is None else (domain,) if isinstance(domain, str) else tuple(domain)
    for name in wanted:
        if name not in known:
            raise InputError(f"no physics checks for domain {name!r}; known: {', '.join(known)}")
    rows: list[CheckRow] = []
    for name in wanted:
        for fn in _REGISTRY[name]:
            t0 = time.perf_counter()
            rows.extend(fn(size))
            if progress is not None:
                progress(f"{name}: {fn.__name__} ({time.perf_counter() - t0:.1f} s)")
    return rows


def format_table(rows: Sequence[CheckRow]) -> str:
    """The rows as an aligned text table (check, domain, case, measured, expected, result)."""
    head = ("check", "domain", "case", "measured", "expected", "result")
    body = [(r.check, r.domain, r.case, r.measured, r.expected, "pass" if r.passed else "FAIL") for r in rows]
    widths = [max(len(line[k]) for line in [head, *body]) for k in range(len(head))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip() for line in [head, *body]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def write_json(rows: Sequence[CheckRow], path: str | Path, *, size: str) -> None:
    """Write the rows (and the size they were run at) to ``path`` as JSON."""
    out = Path(path)
    try:
        out.write_text(json.dumps({"size": size, "rows": [asdict(r) for r in rows]}, indent=1) + "\n")
    except OSError as err:
        raise InputError(f"{out}: cannot write the JSON report ({err.strerror})") from None
