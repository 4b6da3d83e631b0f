"""What a truncated MCAP file still holds: every complete record before the cut.

A recorder killed mid-write (power cut, ``kill -9``, a full disk) leaves an MCAP file without its
summary and footer, so an indexed reader refuses it whole. MCAP's data section is a sequence of
self-delimiting records, though, so it can be walked from the start: :class:`SalvageReader` keeps
every schema, channel and message record that is complete, every chunk whose record is complete and
whose data decompresses (and matches its CRC when it has one), and stops at the first record that
is cut off or damaged. The bytes from there on are dropped and described in :class:`SalvageReport`.

Only what a reader of a rosbag2 bag needs is implemented: ``connections`` (topic and message type),
``start_time``/``end_time`` and ``messages(connections=...)`` in log-time order, like rosbags' reader.
"""

from __future__ import annotations

import heapq
import struct
from binascii import crc32
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, NamedTuple

__all__ = ["MCAP_MAGIC", "SalvageError", "SalvageReader", "SalvageReport", "is_unfinished_mcap", "mcap_files"]

MCAP_MAGIC = b"\x89MCAP0\r\n"

# MCAP record opcodes (https://mcap.dev/spec).
_FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _DATA_END = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F
_NAMES = {
    0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message", 0x06: "chunk",
    0x07: "message index", 0x08: "chunk index", 0x09: "attachment", 0x0A: "attachment index",
    0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index", 0x0E: "summary offset",
    0x0F: "data end",
}
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start time, end time, uncompressed size, uncompressed CRC


class SalvageError(Exception):
    """The file is not an MCAP file at all (nothing can be salvaged)."""


class Connection(NamedTuple):
    """One topic of the salvaged bag (the fields of rosbags' connections that wam reads)."""

    id: int
    topic: str
    msgtype: str


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd  # Python >= 3.14
        except ImportError:
            from backports import zstd
        return zstd.decompress(data)
    if compression == "lz4":
        from lz4.frame import decompress

        return decompress(data)
    raise ValueError(f"unknown chunk compression {compression!r}")


def _string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError("string runs past its record")
    return bytes(buf[pos + 4 : end]).decode(), end


@dataclass
class SalvageReport:
    """What one MCAP file gave up: the readable part and what was dropped after it.

    Attributes:
        path: The MCAP file.
        file_bytes: Its size [bytes].
        kept_bytes: Bytes from the start that were read (everything after is dropped).
        chunks: Complete chunks read.
        messages: Messages read.
        start_ns, end_ns: Log times of the first and last message read (None: none).
        stop: Why reading stopped ("" when the file is complete).
        resumes_ns: Log time of the first message of the bag's later files (None: no later file), so
            that what the cut dropped is the span from ``end_ns`` to it.
    """

    path: Path
    file_bytes: int
    kept_bytes: int = 0
    chunks: int = 0
    messages: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    stop: str = ""
    resumes_ns: int | None = None

    @property
    def complete(self) -> bool:
        return not self.stop

    def describe(self) -> str:
        """One line: what was kept and what was dropped."""
        span = (
            f"t={self.start_ns * 1e-9:.3f} s .. {self.end_ns * 1e-9:.3f} s"
            if self.messages
            else "no message"
        )
        dropped = self.file_bytes - self.kept_bytes
        return (
            f"{self.path}: kept {self.messages} messages ({span}) from {self.chunks} complete chunks, "
            f"the first {self.kept_bytes:,} of {self.file_bytes:,} bytes; dropped the last {dropped:,} "
            f"bytes: {self.stop}"
        )


@dataclass
class _Chunk:
    start_ns: int
    end_ns: int
    data_offset: int
    size: int
    compression: str
    uncompressed_size: int
    crc: int
    file: int
    channels: set[int] = field(default_factory=set)


def is_unfinished_mcap(path: Path) -> bool:
    """True for a file that starts as MCAP but does not end with MCAP's closing magic (cut off)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
            size = fh.seek(0, 2)
            if head != MCAP_MAGIC or size < 2 * len(MCAP_MAGIC):
                return head == MCAP_MAGIC
            fh.seek(size - len(MCAP_MAGIC))
            return fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC
    except OSError:
        return False


def mcap_files(path: Path) -> list[Path]:
    """The MCAP files of a bag: the file itself, or a rosbag2 directory's in recording order.

    The order is metadata.yaml's ``relative_file_paths`` where that file exists and lists them (a
    killed recorder may not have written it), else the names sorted naturally (``bag_0``, ``bag_1``
    ... ``bag_10``).
    """
    if path.is_file():
        return [path]
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            import yaml

            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            files = [path / Path(p).name for p in info["relative_file_paths"]]
            if files and all(f.suffix == ".mcap" and f.is_file() for f in files):
                return files
        except Exception:  # a half-written metadata.yaml: fall back to the directory's files
            pass

    def natural(p: Path):
        import re

        return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", p.name)]

    return sorted(path.glob("*.mcap"), key=natural)


class SalvageReader:
    """The complete records of one or more MCAP files (a bag), read without their summary.

    Args:
        files: The bag's MCAP files in recording order (:func:`mcap_files`).

    Attributes:
        connections: One per (topic, message type), in order of first appearance.
        reports: One :class:`SalvageReport` per file.
    """

    def __init__(self, files: Iterable[Path]):
        self.files = [Path(f) for f in files]
        self.connections: list[Connection] = []
        self.reports: list[SalvageReport] = []
        self._chunks: list[_Chunk] = []
        # Top-level (unchunked) messages: (log time, file index, offset, size, connection id).
        self._loose: list[tuple[int, int, int, int, int]] = []
        self._handles: list[BinaryIO] = []
        self._by_key: dict[tuple[str, str], int] = {}
        # Per file: schema id -> message type, channel id -> connection id (None: no schema).
        # Channel ids are unique within a file and a chunk may use a channel an earlier one defined.
        self._defs: list[tuple[dict[int, str], dict[int, int | None]]] = []

    def open(self) -> None:
        for k, path in enumerate(self.files):
            fh = path.open("rb")
            self._handles.append(fh)
            self.reports.append(self._scan(fh, k, path))
        for k, report in enumerate(self.reports):
            later = [r.start_ns for r in self.reports[k + 1 :] if r.start_ns is not None]
            report.resumes_ns = min(later) if later else None

    def close(self) -> None:
        for fh in self._handles:
            fh.close()
        self._handles.clear()

    @property
    def start_time(self) -> int:
        starts = [r.start_ns for r in self.reports if r.start_ns is not None]
        return min(starts) if starts else 0

    @property
    def end_time(self) -> int:
        ends = [r.end_ns for r in self.reports if r.end_ns is not None]
        return max(ends) + 1 if ends else 0

    # -- scanning --------------------------------------------------------------------------------

    def _connection(self, topic: str, msgtype: str) -> int:
        key = (topic, msgtype)
        if key not in self._by_key:
            self._by_key[key] = len(self.connections) + 1
            self.connections.append(Connection(len(self.connections) + 1, topic, msgtype))
        return self._by_key[key]

    def _records(self, buf: bytes | memoryview, schemas, channels, on_message) -> None:
        """Schema, channel and message records of a chunk's (complete, checked) data."""
        pos, n = 0, len(buf)
        while pos < n:
            if pos + 9 > n:
                raise ValueError("record header runs past the chunk")
            op = buf[pos]
            (length,) = _U64.unpack_from(buf, pos + 1)
            body, pos = pos + 9, pos + 9 + length
            if pos > n:
                raise ValueError(f"{_NAMES.get(op, hex(op))} record runs past the chunk")
            self._record(op, buf, body, length, schemas, channels, on_message)

    def _record(self, op, buf, body, length, schemas, channels, on_message) -> None:
        if op == _SCHEMA:
            (sid,) = _U16.unpack_from(buf, body)
            name, _ = _string(buf, body + 2)
            schemas[sid] = name
        elif op == _CHANNEL:
            cid, sid = struct.unpack_from("<HH", buf, body)
            topic, _ = _string(buf, body + 4)
            # A channel without a known schema has no message type: its messages cannot be decoded.
            channels[cid] = self._connection(topic, schemas[sid]) if sid in schemas else None
        elif op == _MESSAGE:
            cid, _, log_time, _ = _MSG_HEAD.unpack_from(buf, body)
            on_message(cid, log_time, body + _MSG_HEAD.size, length - _MSG_HEAD.size)

    def _scan(self, fh: BinaryIO, file_index: int, path: Path) -> SalvageReport:
        size = fh.seek(0, 2)
        fh.seek(0)
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise SalvageError(f"{path} is not an MCAP file (no MCAP magic at its start)")
        report = SalvageReport(path, size)
        schemas: dict[int, str] = {}
        channels: dict[int, int | None] = {}
        self._defs.append((schemas, channels))
        pos = len(MCAP_MAGIC)
        times: list[int] = []

        def stop(reason: str) -> SalvageReport:
            report.kept_bytes, report.stop = pos, reason
            return counted()

        def counted() -> SalvageReport:
            if times:
                report.messages, report.start_ns, report.end_ns = len(times), min(times), max(times)
            return report

        while True:
            report.kept_bytes = pos
            fh.seek(pos)
            head = fh.read(9)
            if len(head) == 0:
                return stop(f"the file ends at byte {pos:,} without MCAP's summary and footer")
            if len(head) < 9:
                return stop(f"the file ends inside a record header at byte {pos:,}")
            op = head[0]
            (length,) = _U64.unpack_from(head, 1)
            name = _NAMES.get(op, f"0x{op:02x}")
            if pos + 9 + length > size:
                return stop(
                    f"the file ends inside a {name} record at byte {pos:,} "
                    f"({length + 9:,} bytes long, {size - pos:,} left)"
                )
            if op in (_FOOTER, _DATA_END):
                # The data section ended normally: the rest is the summary, which repeats what was read.
                if is_unfinished_mcap(path):
                    return stop(
                        f"the summary after byte {pos:,} is cut off (every message before it was read)"
                    )
                report.kept_bytes, report.stop = size, ""
                break
            try:
                if op == _CHUNK:
                    self._scan_chunk(fh, pos, length, file_index, schemas, channels, times)
                    report.chunks += 1
                elif op in (_SCHEMA, _CHANNEL, _MESSAGE):
                    buf = fh.read(length)

                    def loose(cid, log_time, off, n, _pos=pos):
                        conn = channels.get(cid)
                        if conn is not None:
                            self._loose.append((log_time, file_index, _pos + 9 + off, n, conn))
                            times.append(log_time)

                    self._record(op, buf, 0, length, schemas, channels, loose)
            except Exception as err:  # struct, decoding, a decompressor's own error type: all damage
                return stop(f"the {name} record at byte {pos:,} is damaged ({type(err).__name__}: {err})")
            pos += 9 + length
        return counted()

    def _scan_chunk(self, fh, pos, length, file_index, schemas, channels, times) -> None:
        head = fh.read(_CHUNK_HEAD.size)
        start_ns, end_ns, usize, crc = _CHUNK_HEAD.unpack(head)
        rest = fh.read(min(length - _CHUNK_HEAD.size, 4096))
        compression, off = _string(rest, 0)
        (csize,) = _U64.unpack_from(rest, off)
        data_offset = pos + 9 + _CHUNK_HEAD.size + off + 8
        if data_offset + csize > pos + 9 + length:
            raise ValueError("its compressed data runs past the record")
        chunk = _Chunk(start_ns, end_ns, data_offset, csize, compression, usize, crc, file_index)
        raw = self._chunk_data(fh, chunk)
        pending: list[tuple[int, int]] = []

        def on_message(cid, log_time, _off, _n):
            conn = channels.get(cid)
            if conn is not None:
                pending.append((conn, log_time))

        self._records(raw, schemas, channels, on_message)
        # The chunk is whole: only now do its messages count.
        for conn, log_time in pending:
            chunk.channels.add(conn)
            times.append(log_time)
        self._chunks.append(chunk)

    @staticmethod
    def _chunk_data(fh: BinaryIO, chunk: _Chunk) -> bytes:
        fh.seek(chunk.data_offset)
        data = fh.read(chunk.size)
        if len(data) != chunk.size:
            raise ValueError("its data is cut off")
        raw = _decompress(data, chunk.compression, chunk.uncompressed_size)
        if len(raw) != chunk.uncompressed_size:
            raise ValueError(f"it decompresses to {len(raw)} bytes, not {chunk.uncompressed_size}")
        if chunk.crc and crc32(raw) != chunk.crc:
            raise ValueError("its CRC does not match its data")
        return raw

    # -- reading ---------------------------------------------------------------------------------

    def _chunk_messages(self, chunk: _Chunk, wanted: dict[int, Connection], start: int, stop: int
                        ) -> Iterator[tuple]:
        # First a marker at the chunk's start time, so that merging many chunks reads each one only
        # when the merge reaches it (not all of them up front).
        yield chunk.start_ns, None, None
        raw = memoryview(self._chunk_data(self._handles[chunk.file], chunk))
        schemas, channels = self._defs[chunk.file]
        out: list[tuple[int, int, int, int, int]] = []

        def on_message(cid, log_time, off, n):
            conn = channels.get(cid)
            if conn in wanted and start <= log_time < stop:
                out.append((log_time, len(out), off, n, conn))

        self._records(raw, schemas, channels, on_message)
        out.sort()
        for log_time, _, off, n, conn in out:
            yield log_time, wanted[conn], bytes(raw[off : off + n])

    def messages(
        self, connections: Iterable[Connection] = (), start: int | None = None, stop: int | None = None
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """``(connection, log time [ns], CDR bytes)`` of the given connections, in log-time order,
        received in ``[start, stop)`` (chunks outside it are not read)."""
        wanted = {c.id: c for c in connections}
        lo = -(2**63) if start is None else start
        hi = 2**63 if stop is None else stop
        sources = [
            self._chunk_messages(c, wanted, lo, hi)
            for c in self._chunks
            if c.channels & wanted.keys() and c.end_ns >= lo and c.start_ns < hi
        ]
        loose = sorted(x for x in self._loose if x[4] in wanted and lo <= x[0] < hi)
        if loose:
            sources.append(self._loose_messages(loose, wanted))
        for log_time, conn, data in heapq.merge(*sources, key=lambda m: m[0]):
            if conn is not None:
                yield conn, log_time, data

    def _loose_messages(self, loose, wanted) -> Iterator[tuple]:
        for log_time, file_index, off, n, conn in loose:
            fh = self._handles[file_index]
            fh.seek(off)
            yield log_time, wanted[conn], fh.read(n)
