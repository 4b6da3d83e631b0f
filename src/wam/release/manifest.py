"""The release manifest: which artefacts a release folder holds, their files, sizes and SHA-256 digests.

A release folder (what ``wam release`` writes and ``wam fetch`` reads, at any fsspec URL) is::

    RELEASE/manifest.json
    RELEASE/NAME/README.md           the model (or data) card
    RELEASE/NAME/...                 the artefact's files (weights, config, metrics; or a zarr store)

``manifest.json``::

    {"format": "wam-release", "format_version": 1,
     "artefacts": {"NAME": {"kind": "world-model" | "proposal" | "store",
                            "summary": "one line", "wam_version": "0.1.0",
                            "files": [{"path": "model.safetensors", "sha256": "<64 hex>", "bytes": 42049232},
                                      ...]}}}

Each file's ``path`` is relative to ``NAME/`` and uses ``/``. A fetched copy keeps its entry (and the
source it came from) as ``artefact.json`` in its folder, so it can be checked without the source.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any, BinaryIO

from wam.errors import InputError

__all__ = [
    "ENTRY",
    "FORMAT",
    "FORMAT_VERSION",
    "KINDS",
    "MANIFEST",
    "ArtefactError",
    "check_entry",
    "check_name",
    "file_records",
    "manifest_text",
    "parse_manifest",
    "sha256_of",
]

MANIFEST = "manifest.json"
ENTRY = "artefact.json"
FORMAT = "wam-release"
FORMAT_VERSION = 1
KINDS = ("world-model", "proposal", "store")
# A name is one path component: lower-case words joined by '-', '.' or '_' ("minslope-dignet-l").
_NAME = re.compile(r"[a-z0-9][a-z0-9._-]{0,99}")
_SHA256 = re.compile(r"[0-9a-f]{64}")
_BLOCK = 1 << 20


class ArtefactError(InputError):
    """A released artefact that cannot be found, read or trusted (names the artefact and what to do)."""


def check_name(name: str) -> str:
    """``name`` when it is a valid artefact name (lower case, digits, ``-._``, no ``/``)."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or ".." in name:
        raise InputError(f"artefact name {name!r}: use lower-case letters, digits and '-', '.' or '_' "
                         "(one path component, such as minslope-dignet-l)")
    return name


def sha256_of(stream: BinaryIO, *, out: BinaryIO | None = None) -> tuple[str, int]:
    """``(hex SHA-256, bytes)`` of a binary stream read to its end, copied into ``out`` if given."""
    digest, size = hashlib.sha256(), 0
    while block := stream.read(_BLOCK):
        digest.update(block)
        size += len(block)
        if out is not None:
            out.write(block)
    return digest.hexdigest(), size


def file_records(folder: str | os.PathLike, names: Iterable[str]) -> list[dict[str, Any]]:
    """The manifest records (``path``, ``sha256``, ``bytes``) of files under ``folder``, sorted by path."""
    folder = Path(folder)
    records = []
    for name in sorted(set(names)):
        with open(folder / name, "rb") as f:
            sha, size = sha256_of(f)
        records.append({"path": name, "sha256": sha, "bytes": size})
    return records


def check_entry(name: str, entry: Any, *, source: str) -> dict[str, Any]:
    """``entry`` when it is a well-formed manifest entry of artefact ``name`` (else one clear error)."""
    problem = None
    if not isinstance(entry, dict):
        problem = "its entry is not an object"
    elif entry.get("kind") not in KINDS:
        problem = f"kind {entry.get('kind')!r} is not one of {', '.join(KINDS)}"
    elif not isinstance(entry.get("files"), list) or not entry["files"]:
        problem = "it lists no files"
    else:
        for rec in entry["files"]:
            path = rec.get("path") if isinstance(rec, dict) else None
            if (not isinstance(path, str) or not path or path.startswith("/")
                    or any(part in ("", ".", "..") for part in path.split("/"))):
                problem = f"file {path!r} is not a relative path inside the artefact"
            elif not _SHA256.fullmatch(str(rec.get("sha256", ""))):
                problem = f"file {path} has no SHA-256 digest"
            elif not isinstance(rec.get("bytes"), int) or rec["bytes"] < 0:
                problem = f"file {path} has no size"
            if problem:
                break
    if problem:
        raise ArtefactError(f"{name}: the manifest at {source} is damaged ({problem}); "
                            "rebuild the release with `wam release`")
    return entry


def parse_manifest(text: str | bytes, *, source: str) -> dict[str, dict[str, Any]]:
    """The ``{name: entry}`` of a manifest's text (``source`` names it in errors)."""
    try:
        body = json.loads(text)
    except (ValueError, UnicodeDecodeError) as err:
        raise ArtefactError(f"{source}: the release manifest is not JSON ({err})") from None
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        raise ArtefactError(f"{source}: not a wam release manifest (no \"format\": \"{FORMAT}\")")
    version = body.get("format_version")
    if not isinstance(version, int):
        raise ArtefactError(f"{source}: the release manifest has no integer \"format_version\"")
    if version > FORMAT_VERSION:
        raise ArtefactError(f"{source}: release format {body.get('format_version')} is newer than this wam "
                            f"reads ({FORMAT_VERSION}); upgrade wam")
    artefacts = body.get("artefacts")
    if not isinstance(artefacts, dict):
        raise ArtefactError(f"{source}: the release manifest has no \"artefacts\" object")
    return {str(k): check_entry(str(k), v, source=source) for k, v in artefacts.items()}


def manifest_text(artefacts: dict[str, dict[str, Any]]) -> str:
    """The manifest file's text for ``{name: entry}`` (names sorted, so a rebuild is byte-identical)."""
    body = {"format": FORMAT, "format_version": FORMAT_VERSION,
            "artefacts": {k: artefacts[k] for k in sorted(artefacts)}}
    return json.dumps(body, indent=2, sort_keys=True) + "\n"
