"""Released artefacts: trained runs and small sample stores packed with a card, and fetched by name.

``wam release`` (:mod:`wam.release.pack`) writes a release folder (``manifest.json`` and one folder per
artefact, see :mod:`wam.release.manifest`); a maintainer publishes that folder anywhere fsspec reaches.
``wam fetch`` (:mod:`wam.release.fetch`) copies an artefact from it into the local cache, checking every
file's SHA-256. Loaders that take a run folder (``WorldModel.load``, ``ProposalModel.load``) also take
an artefact's name (:func:`resolve_artefact`).
"""

from wam.release.fetch import (
    CACHE_ENV,
    SOURCE_ENV,
    artefact_source,
    cache_root,
    cached_artefact,
    fetch_artefact,
    read_manifest,
    resolve_artefact,
)
from wam.release.manifest import ENTRY, MANIFEST, ArtefactError
from wam.release.pack import release_proposal, release_store, release_world_model

__all__ = [
    "CACHE_ENV",
    "ENTRY",
    "MANIFEST",
    "SOURCE_ENV",
    "ArtefactError",
    "artefact_source",
    "cache_root",
    "cached_artefact",
    "fetch_artefact",
    "read_manifest",
    "release_proposal",
    "release_store",
    "release_world_model",
    "resolve_artefact",
]
