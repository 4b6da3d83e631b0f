"""``wam fetch``: copy a released artefact from a release folder at any fsspec URL into the local cache.

The source is ``source`` (``wam fetch --from``), else the ``WAM_ARTEFACTS_URL`` environment variable: a
local folder, ``file://``, ``https://`` (aiohttp, in the train extra), ``s3://`` (``s3fs``), ``hf://``
(``huggingface_hub``) or any other URL fsspec opens. The cache is ``cache``, else ``WAM_CACHE``, else
``~/.cache/wam``; an artefact lands in ``<cache>/artefacts/<name>/``. Every file is checked against the
manifest's size and SHA-256 while it is copied; the copy is built in a hidden sibling folder and renamed
into place, so a failed fetch leaves the cache as it was.

:func:`resolve_artefact` is the one place where a name is taken for a folder: a run folder that does
not exist but is a fetched artefact's name (or can be fetched from ``WAM_ARTEFACTS_URL``) loads from
the cache, so ``WorldModel.load("minslope-dignet-l")``, ``ProposalModel.load("minslope-proposal")`` and
``wam plan evaluate --world-model minslope-dignet-l`` work.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

from wam.errors import InputError
from wam.release.manifest import (
    ENTRY,
    MANIFEST,
    ArtefactError,
    check_entry,
    check_name,
    parse_manifest,
    sha256_of,
)

__all__ = [
    "CACHE_ENV",
    "SOURCE_ENV",
    "artefact_source",
    "cache_root",
    "cached_artefact",
    "fetch_artefact",
    "read_manifest",
    "resolve_artefact",
]

CACHE_ENV = "WAM_CACHE"
SOURCE_ENV = "WAM_ARTEFACTS_URL"


def cache_root(cache: str | os.PathLike | None = None) -> Path:
    """The folder fetched artefacts live in: ``<cache or $WAM_CACHE or ~/.cache/wam>/artefacts``."""
    base = cache or os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "wam"
    return Path(base).expanduser() / "artefacts"


def artefact_source(source: str | None = None, *, name: str = "artefacts") -> str:
    """``source``, else ``$WAM_ARTEFACTS_URL``; without either, one error saying how to set one."""
    chosen = source or os.environ.get(SOURCE_ENV)
    if not chosen:
        raise ArtefactError(f"{name}: no artefact source configured; pass --from URL (a release folder "
                            f"written by `wam release`) or set {SOURCE_ENV}")
    return str(chosen)


def _filesystem(source: str):
    if importlib.util.find_spec("fsspec") is None:
        raise ArtefactError(f"{source}: fetching artefacts needs fsspec (pip install 'wam[train]')")
    from wam.schemas.store.remote import url_filesystem

    try:
        fs, root = url_filesystem(source if "://" in source else os.path.abspath(os.path.expanduser(source)))
    except InputError as err:  # an unknown scheme, or its package is not installed
        raise ArtefactError(str(err)) from None
    return fs, root.rstrip("/")


def read_manifest(source: str) -> dict[str, dict[str, Any]]:
    """The ``{name: entry}`` of the release at ``source``."""
    fs, root = _filesystem(source)
    try:
        text = fs.cat_file(f"{root}/{MANIFEST}")
    except FileNotFoundError:
        raise ArtefactError(f"{source}: no release there ({MANIFEST} is missing); check --from or "
                            f"{SOURCE_ENV}") from None
    except Exception as err:  # network and permission errors of any fsspec backend
        raise ArtefactError(f"{source}: the release cannot be read ({type(err).__name__}: {err}); check "
                            f"the URL and the connection") from None
    return parse_manifest(text, source=f"{source}/{MANIFEST}")


def _entry_on_disk(folder: Path) -> dict[str, Any] | None:
    try:
        return json.loads((folder / ENTRY).read_text())
    except (OSError, ValueError):
        return None


def _same_files(a: dict[str, Any], b: dict[str, Any]) -> bool:
    def key(entry):
        return sorted((f["path"], f["sha256"], f["bytes"]) for f in entry.get("files", []))

    return a.get("kind") == b.get("kind") and key(a) == key(b)


def _intact(folder: Path, entry: dict[str, Any], *, digests: bool) -> bool:
    """Whether every file of ``entry`` is in ``folder`` with its size (and, with ``digests``, its SHA-256)."""
    for rec in entry["files"]:
        path = folder / rec["path"]
        try:
            if path.stat().st_size != rec["bytes"]:
                return False
            if digests:
                with open(path, "rb") as f:
                    if sha256_of(f)[0] != rec["sha256"]:
                        return False
        except OSError:
            return False
    return True


def cached_artefact(name: str, *, cache: str | os.PathLike | None = None) -> Path | None:
    """The cached folder of artefact ``name`` when it holds every file of its entry at its size, else None."""
    folder = cache_root(cache) / check_name(name)
    entry = _entry_on_disk(folder)
    if entry is None:
        return None
    try:
        entry = check_entry(name, entry, source=str(folder / ENTRY))
    except ArtefactError:
        return None
    return folder if _intact(folder, entry, digests=False) else None


def _copy_file(fs, src: str, dest: Path, rec: dict[str, Any], *, name: str, source: str) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        with fs.open(src, "rb") as fin, open(dest, "wb") as fout:
            sha, size = sha256_of(fin, out=fout)
    except FileNotFoundError:
        raise ArtefactError(f"{name}: {rec['path']} is missing at {source}; the release there is incomplete "
                            "(publish the whole release folder again)") from None
    except OSError as err:
        if err.filename is not None and Path(err.filename) == dest:
            raise  # the cache itself (full disk, read-only): the CLI names the file
        raise ArtefactError(f"{name}: {rec['path']} cannot be read from {source} ({err})") from None
    except Exception as err:  # network errors of any fsspec backend
        raise ArtefactError(f"{name}: {rec['path']} cannot be read from {source} "
                            f"({type(err).__name__}: {err})") from None
    if size != rec["bytes"] or sha != rec["sha256"]:
        raise ArtefactError(
            f"{name}: {rec['path']} from {source} does not match the manifest (SHA-256 {sha[:12]}... of "
            f"{size} bytes, expected {rec['sha256'][:12]}... of {rec['bytes']} bytes): the copy there is "
            "damaged or was replaced; fetch again, or rebuild and republish the release")


def fetch_artefact(name: str, *, source: str | None = None, cache: str | os.PathLike | None = None,
                   force: bool = False) -> Path:
    """Fetch artefact ``name`` into the cache and return its folder.

    A cached copy whose files match the source's manifest (sizes and SHA-256) is kept; ``force``
    copies it again anyway.

    Raises:
        ArtefactError: No source configured, the source unreadable, no such artefact there, or a file
            whose size or SHA-256 differs from the manifest.
    """
    check_name(name)
    source = artefact_source(source, name=name)
    artefacts = read_manifest(source)
    if name not in artefacts:
        have = ", ".join(sorted(artefacts)) or "none"
        raise ArtefactError(f"{name}: no such artefact in the release at {source} (it has: {have}); "
                            "check the name or the source")
    entry = artefacts[name]
    dest = cache_root(cache) / name
    old = _entry_on_disk(dest)
    if not force and old is not None and _same_files(old, entry) and _intact(dest, entry, digests=True):
        return dest
    fs, root = _filesystem(source)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.parent / f".{name}.fetching-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    trash = dest.parent / f".{name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        tmp.mkdir()
        for rec in entry["files"]:
            _copy_file(fs, f"{root}/{name}/{rec['path']}", tmp / rec["path"], rec, name=name, source=source)
        (tmp / ENTRY).write_text(json.dumps({**entry, "name": name, "source": source}, indent=2,
                                            sort_keys=True) + "\n")
        if dest.exists():
            os.rename(dest, trash)
        os.rename(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(trash, ignore_errors=True)
    return dest


def resolve_artefact(path: str | os.PathLike, *, what: str = "run folder") -> Path:
    """``path`` itself when it exists; else, when it is an artefact name, its cached (or fetched) folder.

    The name is looked up in the cache first; a name not cached is fetched from ``$WAM_ARTEFACTS_URL``
    when that is set.

    Raises:
        InputError: ``path`` does not exist and is no artefact name.
        ArtefactError: It is a name, not cached, and cannot be fetched (no source, not in the release).
    """
    p = Path(path)
    text = os.fspath(path)
    if p.exists() or os.sep in text or "/" in text:
        return p
    try:
        check_name(text)
    except InputError:
        return p
    cached = cached_artefact(text)
    if cached is not None:
        return cached
    if not os.environ.get(SOURCE_ENV):
        raise ArtefactError(f"{text}: no such {what}, and no fetched artefact of this name in "
                            f"{cache_root()}; fetch it (wam fetch {text} --from URL) or set {SOURCE_ENV}")
    return fetch_artefact(text)
