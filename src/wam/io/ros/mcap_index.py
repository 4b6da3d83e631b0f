"""The messages of a few topics of an MCAP file, read through its index.

A recorder's chunks mix every topic, so reading the small streams (poses, angles) chunk by chunk
reads the LiDAR clouds beside them too: a continuous log is mostly clouds. MCAP's summary lists each
chunk with the offsets of its message index records, one per channel, which give every message's
place in the chunk; for chunks stored uncompressed a message is then read alone from the file.

:func:`indexed_messages` returns the messages in the order an indexed reader (rosbags) yields them:
file by file, by log time, ties in chunk order and record order. It returns None where the index
cannot serve (no summary, a compressed chunk, a chunk without message index); the caller then reads
the chunks.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from pathlib import Path
from typing import BinaryIO

from wam.io.ros.mcap_salvage import MCAP_MAGIC

__all__ = ["indexed_messages"]

_FOOTER, _CHANNEL, _MESSAGE, _MESSAGE_INDEX, _CHUNK_INDEX = 0x02, 0x04, 0x05, 0x07, 0x08
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_FOOTER_REC = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offset start, CRC
_CHUNK_INDEX_HEAD = struct.Struct("<QQQQ")  # message start/end time, chunk start offset, chunk length
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel id, sequence, log time, publish time
_INDEX_ENTRY = struct.Struct("<QQ")  # log time, offset in the chunk's records


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    return buf[pos + 4 : pos + 4 + n].decode(), pos + 4 + n


def _summary(fh: BinaryIO) -> bytes | None:
    size = fh.seek(0, 2)
    if size < 2 * len(MCAP_MAGIC) + _FOOTER_REC.size:
        return None
    fh.seek(size - len(MCAP_MAGIC) - _FOOTER_REC.size)
    op, _, start, _, _ = _FOOTER_REC.unpack(fh.read(_FOOTER_REC.size))
    if op != _FOOTER or start == 0:
        return None
    fh.seek(start)
    return fh.read(size - len(MCAP_MAGIC) - _FOOTER_REC.size - start)


def _file_messages(fh: BinaryIO, topics: set[str]) -> dict[str, list[tuple[int, bytes]]] | None:
    summary = _summary(fh)
    if summary is None:
        return None
    channels: dict[int, str] = {}
    chunks = []  # (chunk start offset, records start in the file, message index offsets)
    pos = 0
    while pos + 9 <= len(summary):
        op = summary[pos]
        (length,) = _U64.unpack_from(summary, pos + 1)
        body, pos = pos + 9, pos + 9 + length
        if op == _CHANNEL:
            (cid,) = _U16.unpack_from(summary, body)
            topic, _ = _string(summary, body + 4)
            if topic in topics:
                channels[cid] = topic
        elif op == _CHUNK_INDEX:
            _, _, start, _ = _CHUNK_INDEX_HEAD.unpack_from(summary, body)
            at = body + _CHUNK_INDEX_HEAD.size
            (map_len,) = _U32.unpack_from(summary, at)
            offsets = {}
            for k in range(at + 4, at + 4 + map_len, 10):
                (cid,) = _U16.unpack_from(summary, k)
                offsets[cid] = _U64.unpack_from(summary, k + 2)[0]
            compression, _ = _string(summary, at + 4 + map_len + 8)
            if compression:
                return None
            # Chunk record: opcode, length, start/end time, uncompressed size and CRC, compression,
            # records length, then the records.
            chunks.append((start, start + 9 + 28 + 4 + len(compression) + 8, offsets))
    if not chunks:
        return None
    wanted = sorted(channels)
    found: list[tuple[int, int, int, str]] = []  # log time, chunk start, offset, topic
    for start, _, offsets in chunks:
        for cid in wanted:
            if cid not in offsets:
                continue
            fh.seek(offsets[cid])
            head = fh.read(9 + 2 + 4)
            if len(head) < 15 or head[0] != _MESSAGE_INDEX or _U16.unpack_from(head, 9)[0] != cid:
                return None
            (n,) = _U32.unpack_from(head, 11)
            entries = fh.read(n)
            for t, off in _INDEX_ENTRY.iter_unpack(entries):
                found.append((t, start, off, channels[cid]))
    records = {start: data for start, data, _ in chunks}
    found.sort(key=lambda m: m[:3])
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
    for t, start, off, topic in found:
        fh.seek(records[start] + off)
        head = fh.read(_MSG_HEAD.size)
        if len(head) < _MSG_HEAD.size:
            return None
        op, length, _, _, log_time, _ = _MSG_HEAD.unpack(head)
        data = fh.read(length - (_MSG_HEAD.size - 9))
        if op != _MESSAGE or log_time != t or len(data) != length - (_MSG_HEAD.size - 9):
            return None
        out[topic].append((log_time, data))
    return out


def indexed_messages(
    files: Iterable[Path], topics: Iterable[str]
) -> dict[str, list[tuple[int, bytes]]] | None:
    """Undecoded messages ``(log time [ns], CDR bytes)`` of ``topics`` in the MCAP ``files`` (one
    bag's, in recording order), per topic; None where an index cannot serve them."""
    wanted = set(topics)
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in wanted}
    try:
        for path in files:
            with Path(path).open("rb") as fh:
                got = _file_messages(fh, wanted)
            if got is None:
                return None
            for topic, msgs in got.items():
                out[topic].extend(msgs)
    except (OSError, struct.error, UnicodeDecodeError, ValueError):
        return None
    return out
