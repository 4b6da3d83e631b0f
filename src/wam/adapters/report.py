"""The report of a conversion: which inputs were read, and each scoop found, converted or skipped, and why.

Every converter of recorded files (Chrono frames, field logs) returns one :class:`ConversionReport`;
its records are the domain's own (a scoop of a Chrono run, a loading event of a bag), and the
domain's :class:`ReportTerms` name them in the JSON report and the printed summary.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

from wam.errors import InputError
from wam.schemas.atomic_store import atomic_write_text

__all__ = ["ConversionRecord", "ConversionReport", "ReportTerms"]


class ConversionRecord(Protocol):
    """What the report needs of one record (a dataclass)."""

    status: str  # "converted" or "skipped"
    reason: str

    def where(self) -> str:
        """The record in words for the summary: input file, index and its span in the input."""


@dataclass(frozen=True)
class ReportTerms:
    """A domain's words in its report."""

    source: str  # one input, for the summary: "run", "bag"
    record: str  # one record, for the summary: "scoop", "loading event"
    sources_key: str  # JSON key of the inputs: "runs", "bags"
    records_key: str  # JSON key of the records: "scoops", "events"
    # Whether a converted record may lack its volume label (``volume_valid`` false): the report then
    # counts those (JSON ``without_label``, and in the summary).
    optional_label: bool = False
    # Whether an input may be read only in part (a cut-off bag salvaged up to its last whole chunk): the
    # report then lists one line per such input (JSON ``salvaged``, and in the summary).
    partial_sources: bool = False


@dataclass
class ConversionReport:
    """What a conversion found, converted and skipped, and why."""

    store: str
    sources: list[str]
    records: list[Any] = field(default_factory=list)
    seconds: float = 0.0
    #: One line per input read only in part: what was kept and what was dropped.
    salvaged: list[str] = field(default_factory=list)
    terms: ReportTerms = field(kw_only=True)

    @property
    def converted(self) -> list[Any]:
        return [r for r in self.records if r.status == "converted"]

    @property
    def skipped(self) -> list[Any]:
        return [r for r in self.records if r.status == "skipped"]

    @property
    def without_label(self) -> int:
        """Converted records without a volume label (0 where the domain always has one)."""
        if not self.terms.optional_label:
            return 0
        return sum(1 for r in self.converted if not r.volume_valid)

    def to_dict(self) -> dict[str, Any]:
        t = self.terms
        doc: dict[str, Any] = {"store": self.store, t.sources_key: self.sources, "seconds": self.seconds,
                               "converted": len(self.converted), "skipped": len(self.skipped)}
        if t.optional_label:
            doc["without_label"] = self.without_label
        if t.partial_sources:
            doc["salvaged"] = self.salvaged
        doc[t.records_key] = [asdict(r) for r in self.records]
        return doc

    def write(self, path: str | Path) -> None:
        """Write the JSON report to ``path`` (atomically).

        Raises:
            InputError: ``path`` cannot be written.
        """
        try:
            atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")
        except OSError as err:
            raise InputError(f"report {path}: cannot write it ({err.strerror})") from None

    def summary(self) -> str:
        t = self.terms
        unlabelled = f" ({self.without_label} without a volume label)" if t.optional_label else ""
        lines = [f"{len(self.records)} {t.record}(s) found in {len(self.sources)} {t.source}(s): "
                 f"{len(self.converted)} converted{unlabelled}, {len(self.skipped)} skipped, "
                 f"in {self.seconds:.1f} s"]
        lines += [f"  salvaged {line}" for line in self.salvaged]
        lines += [f"  skipped {r.where()}: {r.reason}" for r in self.skipped]
        return "\n".join(lines)
