"""ROS2 bags (mcap or sqlite3 storage) read and written with ``rosbags``, no ROS installation.

Every failure the user can cause (a missing topic, a wrong message type, a truncated or corrupt
file) is raised as one :class:`wam.errors.InputError` naming the bag, the topic and, where one is
known, the time of the message. A bag whose MCAP file was cut off (a recorder killed mid-write) is
refused unless it is opened with ``salvage=True``: then its complete records are read
(:mod:`wam.io.ros.mcap_salvage`) and what was dropped is in :attr:`BagReader.salvaged`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from wam.errors import InputError
from wam.io.ros.mcap_salvage import SalvageError, SalvageReader, SalvageReport, is_unfinished_mcap, mcap_files

__all__ = ["STORAGES", "BagReader", "BagWriter", "stamp_ns", "time_msg", "typestore"]

# What the refusal of a cut-off MCAP file suggests (the converter's option of that name).
SALVAGE_HINT = "--salvage converts the complete messages before the cut"

# The storage plugins of rosbag2 that wam reads and writes.
STORAGES: dict[str, StoragePlugin] = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

_TYPESTORE = None


def typestore():
    """The ROS2 (Humble) message types; the standard messages wam uses are identical in later distros."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
    return _TYPESTORE


def stamp_ns(stamp: Any) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def time_msg(t_ns: int):
    """Integer nanoseconds as a builtin_interfaces/Time."""
    Time = typestore().types["builtin_interfaces/msg/Time"]
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def _fmt_t(t_ns: int | None) -> str:
    return "" if t_ns is None else f" at t={t_ns * 1e-9:.3f} s"


class BagReader:
    """A ROS2 bag opened for reading (a context manager).

    Args:
        path: The bag.
        salvage: Read what a cut-off MCAP file still holds (every complete chunk and message before
            the cut) instead of refusing it; a bag that opens normally is read normally.

    Attributes:
        path: The bag (a rosbag2 directory, or a single ``.mcap``/``.db3`` file).
        topics: Topic name -> message type of every topic the bag has.
        salvaged: One report per MCAP file that was cut off and salvaged (empty: read whole).
    """

    def __init__(self, path: str | Path, *, salvage: bool = False):
        self.path = Path(path)
        self.salvaged: list[SalvageReport] = []
        if not self.path.exists():
            raise InputError(f"bag {self.path}: does not exist")
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except InputError:
            raise
        except Exception as err:  # rosbags raises many kinds on a corrupt file; all are the user's input
            self._open_unfinished(salvage, err)
        self.topics: dict[str, str] = {c.topic: c.msgtype for c in self._reader.connections}
        self._ts = typestore()
        # Undecoded messages of topics read ahead together (see :meth:`prefetch`).
        self._prefetched: dict[str, list[tuple[int, bytes]]] = {}

    def _open_unfinished(self, salvage: bool, err: Exception) -> None:
        """A bag rosbags refuses: salvage its cut-off MCAP files, or refuse it in one line."""
        files = mcap_files(self.path) if self.path.suffix != ".db3" else []
        cut = [f for f in files if is_unfinished_mcap(f)]
        if not salvage:
            if cut:
                raise InputError(
                    f"bag {self.path}: {cut[0]} is cut off (no MCAP footer: a recorder killed "
                    f"mid-write?); {SALVAGE_HINT}"
                ) from None
            raise InputError(f"bag {self.path}: cannot open it, truncated or corrupt ({err})") from None
        if not files:
            raise InputError(
                f"bag {self.path}: cannot open it, truncated or corrupt ({err}); salvage reads MCAP "
                "files only"
            ) from None
        reader = SalvageReader(files)
        try:
            reader.open()
        except (SalvageError, OSError) as serr:
            reader.close()
            raise InputError(f"bag {self.path}: cannot salvage it ({serr})") from None
        if not any(r.messages for r in reader.reports):
            reader.close()
            raise InputError(
                f"bag {self.path}: nothing to salvage: "
                + "; ".join(r.describe() for r in reader.reports)
            ) from None
        self._reader = reader
        self.salvaged = [r for r in reader.reports if not r.complete]

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            self._reader.close()
        except Exception:
            pass

    @property
    def start_ns(self) -> int:
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        return int(self._reader.end_time)

    def has(self, topic: str) -> bool:
        return topic in self.topics

    def require(self, topic: str, msgtypes: Iterable[str]) -> str:
        """Check that ``topic`` exists with one of ``msgtypes``; return its type.

        Raises:
            InputError: The topic is missing (the message lists the bag's topics) or has another type.
        """
        msgtypes = tuple(msgtypes)
        if topic not in self.topics:
            have = ", ".join(f"{t} [{m}]" for t, m in sorted(self.topics.items())) or "none"
            raise InputError(f"bag {self.path}: topic {topic} is missing; the bag has: {have}")
        if self.topics[topic] not in msgtypes:
            raise InputError(
                f"bag {self.path}: topic {topic} has type {self.topics[topic]}, expected "
                + " or ".join(msgtypes)
            )
        return self.topics[topic]

    def raw(
        self, topics: Iterable[str], *, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, int, bytes]]:
        """Undecoded messages ``(topic, receive time [ns], CDR bytes)`` of ``topics`` in time order.

        ``start_ns``/``stop_ns``: only messages received in ``[start_ns, stop_ns)``; chunks of the
        bag outside that span are not read at all (the index says which hold what).
        """
        wanted = set(topics)
        conns = [c for c in self._reader.connections if c.topic in wanted]
        if not conns:
            return
        last_t: int | None = None
        it = self._reader.messages(connections=conns, start=start_ns, stop=stop_ns)
        while True:
            try:
                conn, t_ns, data = next(it)
            except StopIteration:
                return
            except Exception as err:
                raise InputError(
                    f"bag {self.path}: truncated or corrupt after the message{_fmt_t(last_t)} ({err})"
                ) from None
            last_t = t_ns
            yield conn.topic, int(t_ns), data

    def prefetch(self, topics: Iterable[str]) -> None:
        """Read the messages of ``topics`` in one pass and keep them (undecoded) for :meth:`messages`.

        A bag's chunks mix every topic, so reading each small topic on its own reads every chunk once
        per topic; reading them together reads the bag once.
        """
        wanted = [t for t in dict.fromkeys(topics) if t in self.topics and t not in self._prefetched]
        got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in wanted}
        for topic, t_ns, data in self.raw(wanted):
            got[topic].append((t_ns, data))
        self._prefetched.update(got)

    def decode(self, topic: str, t_ns: int, data: bytes) -> Any:
        """Deserialize one message of ``topic``; a message that does not parse is corrupt input."""
        try:
            return self._ts.deserialize_cdr(data, self.topics[topic])
        except Exception as err:
            raise InputError(
                f"bag {self.path}: topic {topic}: message{_fmt_t(t_ns)} does not decode as "
                f"{self.topics[topic]} ({type(err).__name__}: {err})"
            ) from None

    def messages(self, topic: str, msgtypes: Iterable[str]) -> Iterator[tuple[int, Any]]:
        """Decoded messages ``(receive time [ns], message)`` of one topic, checked with :meth:`require`."""
        self.require(topic, msgtypes)
        if topic in self._prefetched:
            for t_ns, data in self._prefetched[topic]:
                yield t_ns, self.decode(topic, t_ns, data)
            return
        for _, t_ns, data in self.raw([topic]):
            yield t_ns, self.decode(topic, t_ns, data)


class BagWriter:
    """Writes a ROS2 bag with rosbags' writer (a context manager); aborting removes nothing but the bag.

    Args:
        path: The rosbag2 directory to create (must not exist).
        storage: ``"mcap"`` or ``"sqlite3"``.
    """

    def __init__(self, path: str | Path, *, storage: str = "mcap"):
        if storage not in STORAGES:
            raise InputError(f"bag {path}: unknown storage {storage!r}; use one of {', '.join(STORAGES)}")
        self.path = Path(path)
        self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
        self._conns: dict[str, Any] = {}
        self._ts = typestore()
        self.types = self._ts.types

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self._writer.close()

    def add_topic(self, topic: str, msgtype: str) -> None:
        self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=self._ts)

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        """Serialize ``msg`` to CDR and write it on ``topic`` (added on first use) at ``t_ns``."""
        if topic not in self._conns:
            self.add_topic(topic, msg.__msgtype__)
        self._writer.write(self._conns[topic], int(t_ns), self._ts.serialize_cdr(msg, msg.__msgtype__))

    def write_raw(self, topic: str, msgtype: str, t_ns: int, data: bytes) -> None:
        """Write already serialized bytes (used by tests that corrupt a message on purpose)."""
        if topic not in self._conns:
            self.add_topic(topic, msgtype)
        self._writer.write(self._conns[topic], int(t_ns), data)
