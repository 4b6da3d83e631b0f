"""Stores at fsspec URLs (``memory://``, ``file://``, ``s3://``, ``gs://`` ...): read one, publish one.

The writer works on a local directory (atomic renames and a file lock are what make it crash safe);
an object store gets a committed store by :func:`publish_store`, which uploads every file and the root
``zarr.json`` last. A reader of the URL sees the committed marker of the last upload that finished
and, under it, only chunks whose committed rows are those the marker names: an append rewrites the
last partial chunk with its committed rows unchanged, so publishing a grown store over an older copy
never shows a reader a half-updated store. :meth:`wam.schemas.store.SampleStore.open` reads a URL
through zarr's ``FsspecStore`` (the filesystem's package must be installed: ``s3fs`` for ``s3://``).

The command-line tools take URLs too: a generator writes into a local stage folder and publishes it
when it finishes (:func:`staged_output`); the validator checks a downloaded copy (:func:`local_copy`),
since its checks list and read files; the trainer reads the URL itself.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import zarr

from wam.errors import InputError, StoreError

__all__ = ["is_url", "local_copy", "open_url_group", "publish_store", "stage_path", "staged_output",
           "url_filesystem"]


def is_url(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a store by URL (``scheme://...``) rather than a local directory."""
    return isinstance(path, str) and "://" in path


def url_filesystem(url: str, storage_options: Mapping[str, Any] | None = None):
    """``(filesystem, path)`` of an fsspec URL; an unknown scheme or a missing package is one InputError."""
    import fsspec

    try:
        return fsspec.core.url_to_fs(url, **dict(storage_options or {}))
    except ImportError as err:
        # fsspec names the missing package (s3fs, gcsfs, ...); wam's `remote` extra installs s3fs
        raise InputError(f"{url}: this URL's filesystem needs a package that is not installed "
                         f"(pip install 'wam[remote]' for s3://; {err})") from None
    except ValueError as err:
        raise InputError(f"{url}: cannot open the filesystem of this URL ({err})") from None


def open_url_group(url: str, *, storage_options: Mapping[str, Any] | None = None
                   ) -> tuple[zarr.Group, Callable[[str], bool]]:
    """The store's group at ``url`` (read-only, consolidated metadata) and a test of a key's presence."""
    from zarr.storage import FsspecStore

    fs, root = url_filesystem(url, storage_options)
    root = root.rstrip("/")
    if not fs.exists(f"{root}/zarr.json"):
        raise StoreError(f"{url}: zarr.json is missing; not a zarr store")
    try:
        store = FsspecStore.from_url(url, read_only=True, storage_options=dict(storage_options or {}))
        group = zarr.open_group(store=store, mode="r", use_consolidated=True)
    except Exception as err:  # zarr and fsspec raise many kinds
        raise StoreError(f"{url}: cannot open the zarr group ({type(err).__name__}: {err})") from err
    return group, lambda key: fs.exists(f"{root}/{key}")


def publish_store(path: str | os.PathLike, url: str, *,
                  storage_options: Mapping[str, Any] | None = None) -> int:
    """Upload the committed store at local ``path`` to ``url``; returns the files uploaded.

    The store's writer lock is held while it uploads (a running writer makes it fail, never upload a
    store between commits); the root ``zarr.json`` goes last.
    """
    from wam.schemas.atomic_store import WriterLock
    from wam.schemas.store.reader import SampleStore

    path = Path(path)
    SampleStore.open(path)  # a committed, readable store, or a one-line error naming it
    fs, root = url_filesystem(url, storage_options)
    root = root.rstrip("/")
    with WriterLock(path):
        files = sorted(f for f in path.rglob("*") if f.is_file()
                       and not any(part.startswith(".") for part in f.relative_to(path).parts))
        files.sort(key=lambda f: f.relative_to(path) == Path("zarr.json"))  # the marker last
        for f in files:
            key = f.relative_to(path).as_posix()
            fs.makedirs(f"{root}/{key}".rsplit("/", 1)[0], exist_ok=True)
            fs.pipe_file(f"{root}/{key}", f.read_bytes())
    return len(files)


def stage_path(url: str) -> Path:
    """The local folder a store bound for ``url`` is written in: ``$WAM_STAGE_DIR`` (default
    ``~/.cache/wam/stage``), then the URL's scheme and path (``s3://bucket/x.zarr`` ->
    ``.../stage/s3/bucket/x.zarr``)."""
    base = Path(os.environ.get("WAM_STAGE_DIR") or Path.home() / ".cache" / "wam" / "stage")
    scheme, rest = url.split("://", 1)
    parts = [p for p in rest.split("/") if p not in ("", ".", "..")]
    if not parts:
        raise InputError(f"{url}: the URL names no store (expected {scheme}://BUCKET/PATH)")
    return base.joinpath(scheme, *parts)


@contextmanager
def staged_output(out: str | os.PathLike, *,
                  storage_options: Mapping[str, Any] | None = None) -> Iterator[Path]:
    """The local directory a writer writes the store ``out`` in.

    A local ``out`` is itself. For a URL it is :func:`stage_path`, published to the URL with
    :func:`publish_store` when the block ends without an error; the stage is kept, so a killed run
    resumes from it and a later run that grows the store publishes the grown store.
    """
    if not is_url(out):
        yield Path(out)
        return
    url = str(out)
    url_filesystem(url, storage_options)  # an unknown scheme or a missing package fails before any work
    stage = stage_path(url)
    stage.parent.mkdir(parents=True, exist_ok=True)
    yield stage
    publish_store(stage, url, storage_options=storage_options)


@contextmanager
def local_copy(url: str, *, storage_options: Mapping[str, Any] | None = None) -> Iterator[Path]:
    """The store at ``url`` downloaded into a temporary directory, removed after the block."""
    fs, root = url_filesystem(url, storage_options)
    root = root.rstrip("/")
    if not fs.exists(f"{root}/zarr.json"):
        raise StoreError(f"{url}: zarr.json is missing; not a zarr store")
    with tempfile.TemporaryDirectory(prefix="wam-store-") as tmp:
        dest = Path(tmp) / (root.rsplit("/", 1)[-1] or "store")
        try:
            for key in fs.find(root):
                target = dest / key[len(root):].lstrip("/")
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(fs.cat_file(key))
        except OSError as err:
            raise StoreError(f"{url}: cannot download the store ({type(err).__name__}: {err})") from err
        yield dest
