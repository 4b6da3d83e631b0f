"""Checks a reader makes on the way: the commit marker is a count, every chunk it needs exists, and a
chunk that fails its checksum or decoding becomes one line naming the array, the chunk and its samples."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import zarr

from wam.errors import StoreError
from wam.schemas.sample import ARRAYS
from wam.schemas.store.layout import chunk_file

__all__ = ["arrays_of_version", "check_chunks", "chunk_error", "committed_problem", "locate_read_error"]

# Arrays added by a schema version (absent from stores of older versions).
_ADDED_IN = {"digest": "2.0"}


def arrays_of_version(version: str) -> tuple[str, ...]:
    """The schema arrays a store of ``version`` holds."""
    return tuple(n for n in ARRAYS if n not in _ADDED_IN or _ADDED_IN[n] <= str(version))


def committed_problem(committed) -> str | None:
    """What is wrong with a ``committed`` marker (None when it is a proper count)."""

    def count(v) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v >= 0

    if not isinstance(committed, dict):
        return f"committed marker is {type(committed).__name__}, not a mapping of counts"
    for key in ("n_samples", "n_episodes"):
        if not count(committed.get(key)):
            return f"committed {key} is {committed.get(key)!r}, not a non-negative integer"
    last = committed.get("last_episode")
    if last is not None and (not isinstance(last, int) or isinstance(last, bool)):
        return f"committed last_episode is {last!r}, not an episode id"
    if (committed["n_samples"] == 0) != (committed["n_episodes"] == 0):
        n, m = committed["n_samples"], committed["n_episodes"]
        return f"committed marker gives {n} samples in {m} episodes"
    return None


def _rows(ci: int, chunk: int, n: int) -> str:
    a, b = ci * chunk, min((ci + 1) * chunk, n)
    return f"samples {a}-{b - 1}" if b - a > 1 else f"sample {a}"


def chunk_error(root: Path, name: str, ci: int, chunk: int, n: int, what: str) -> str:
    return f"{root}: array {name!r}: chunk {ci} ({_rows(ci, chunk, n)}) {what}"


def check_chunks(root: Path, name: str, arr: zarr.Array, chunks: Iterable[int], n: int, *,
                 exists: Callable[[str], bool] | None = None) -> None:
    """Raise :class:`StoreError` when a chunk among ``chunks`` is missing (it would read as fill values).

    ``exists`` tests a key relative to the store's root (a remote store); default: the local file.
    """
    for ci in chunks:
        if exists is not None:
            present = exists(chunk_file(Path(), name, int(ci), arr.ndim).as_posix())
        else:
            present = chunk_file(root, name, int(ci), arr.ndim).is_file()
        if not present:
            raise StoreError(
                chunk_error(root, name, int(ci), arr.chunks[0], n, "is missing; the store is damaged")
            )


def locate_read_error(root: Path, name: str, arr: zarr.Array, chunks: Iterable[int], n: int, err) -> str:
    """The one-line message of a failed read: the first chunk among ``chunks`` that cannot be decoded."""
    chunk = arr.chunks[0]
    for ci in chunks:
        a, b = int(ci) * chunk, min((int(ci) + 1) * chunk, n)
        try:
            arr[a:b]
        except Exception as exc:  # the checksum codec raises ValueError, blosc RuntimeError, ...
            return chunk_error(root, name, int(ci), chunk, n, f"cannot be read: {_first_line(exc)}")
    return f"{root}: array {name!r}: read failed: {_first_line(err)}"


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:160] if text else ''}"
