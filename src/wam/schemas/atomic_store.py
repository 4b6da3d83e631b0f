"""Atomic file writes (:func:`atomic_write`: stores, checkpoints, caches, configs), a zarr
``LocalStore`` whose every write is atomic, and the single-writer lock of a store.

Each key (a chunk or a ``zarr.json``) is written to a hidden temporary file in the same directory and
moved over the old file with ``os.replace``, so a process killed at any instant leaves every file
either old or new, never torn. zarr-python >= 3.1 happens to do the same, but the store's crash safety
is a contract of wam, so it does not rest on a library detail. A killed writer may leave temporary
files (``.<name>.<pid>.<hex>.tmp``); they are invisible to zarr and :func:`remove_stale_temp_files`
deletes them when the writer resumes.

With ``durable=True`` files are also fsynced before the rename; that matters only for power loss, not
for a killed process (the page cache survives the process).

:class:`WriterLock` holds an exclusive ``fcntl.flock`` on ``<store>/.wam-writer.lock`` for the writer's
lifetime, so a second writer of the same store fails at once instead of corrupting shared chunks.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from zarr.core.buffer import Buffer
from zarr.storage import LocalStore

from wam.errors import StoreError

__all__ = [
    "LOCK_NAME",
    "AtomicLocalStore",
    "WriterLock",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "remove_stale_temp_files",
]

LOCK_NAME = ".wam-writer.lock"
_TMP_SUFFIX = ".tmp"


def atomic_write(
    path: str | os.PathLike,
    write: Callable[[BinaryIO], object],
    *,
    exclusive: bool = False,
    durable: bool = False,
) -> None:
    """Write ``path`` atomically: ``write(f)`` fills a temp file in the same directory, then it is renamed.

    A process killed at any instant leaves ``path`` either old or new, never torn. ``write`` gets the
    temp file open for binary writing (``np.savez(f, ...)``, ``torch.save(obj, f)``, ``f.write(b)``).
    With ``exclusive`` the write fails with ``FileExistsError`` when ``path`` exists (``os.link`` is
    atomic and refuses to overwrite). With ``durable`` the file and its directory are fsynced.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}{_TMP_SUFFIX}"
    try:
        with open(tmp, "wb") as f:
            write(f)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        if exclusive:
            os.link(tmp, path)
            tmp.unlink()
        else:
            os.replace(tmp, path)
        if durable:
            fd = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write_bytes(
    path: str | os.PathLike, data, *, exclusive: bool = False, durable: bool = False
) -> None:
    """:func:`atomic_write` of ``data`` (bytes-like)."""
    atomic_write(path, lambda f: f.write(data), exclusive=exclusive, durable=durable)


def atomic_write_text(path: str | os.PathLike, text: str, *, durable: bool = False) -> None:
    """:func:`atomic_write` of ``text`` as UTF-8."""
    atomic_write(path, lambda f: f.write(text.encode()), durable=durable)


class AtomicLocalStore(LocalStore):
    """``LocalStore`` with atomic (temp file + ``os.replace``) writes of every key."""

    def __init__(self, root: Path | str, *, read_only: bool = False, durable: bool = False) -> None:
        super().__init__(root, read_only=read_only)
        self.durable = durable

    def with_read_only(self, read_only: bool = False) -> AtomicLocalStore:
        return type(self)(root=self.root, read_only=read_only, durable=self.durable)

    def _check_value(self, value: Buffer) -> None:
        if not isinstance(value, Buffer):
            raise TypeError(f"AtomicLocalStore.set(): value must be a Buffer, got {type(value)}")

    def set_sync(self, key: str, value: Buffer) -> None:
        self._ensure_open_sync()
        self._check_writable()
        self._check_value(value)
        atomic_write_bytes(self.root / key, value.as_buffer_like(), durable=self.durable)

    async def _set(self, key: str, value: Buffer, exclusive: bool = False) -> None:
        if not self._is_open:
            await self._open()
        self._check_writable()
        self._check_value(value)
        await asyncio.to_thread(
            atomic_write_bytes,
            self.root / key,
            value.as_buffer_like(),
            exclusive=exclusive,
            durable=self.durable,
        )


def remove_stale_temp_files(root: Path) -> int:
    """Delete the temp files a killed writer left under ``root`` (and zarr's ``.partial``); count them."""
    n = 0
    for p in Path(root).rglob("*"):
        name = p.name
        if p.is_file() and (
            (name.startswith(".") and name.endswith(_TMP_SUFFIX)) or name.endswith(".partial")
        ):
            p.unlink(missing_ok=True)
            n += 1
    return n


class WriterLock:
    """Exclusive non-blocking ``flock`` on ``<root>/.wam-writer.lock``, released on close or death."""

    def __init__(self, root: Path) -> None:
        self.path = Path(root) / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreError(
                f"{self.path.parent}: another process is writing this store (lock {self.path.name} is held); "
                "parallel generation must send episodes to a single writer"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> WriterLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
