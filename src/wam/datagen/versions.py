"""Generator versions: a store is only resumed by the generator version that wrote it.

A generator records ``provenance.generator_version`` and raises it whenever its physics or its maps
change; samples of two versions must never share a store. Stores written before a generator had a
version count as version 1.
"""

from __future__ import annotations

from pathlib import Path

from wam.errors import InputError, StoreError

__all__ = ["refuse_other_version"]


def refuse_other_version(out: str | Path, *, generator: str, version: int, name: str, changed: str) -> None:
    """Raise :class:`InputError` when the store at ``out`` was written by another version of ``generator``.

    Args:
        out: The store directory (nothing happens when it does not exist or is not a readable store:
            the writer then says what is wrong with it).
        generator: The provenance's ``generator`` (the generating module, ``"wam.datagen.mpm"``).
        version: This generator's version.
        name: The generator in words, for the message (``"MPM"``).
        changed: What differs between versions, for the message (``"different physics"``).
    """
    from wam.schemas.store import SampleStore

    out = Path(out)
    if not out.exists():
        return
    try:
        provenance = SampleStore.open(out).provenance
    except StoreError:
        return
    found = provenance.get("generator_version")
    if provenance.get("generator") == generator and found != version:
        raise InputError(
            f"{out}: cannot resume: written by {name} generator version {found if found else 1}, "
            f"this is version {version} ({changed}); write a new store"
        )
