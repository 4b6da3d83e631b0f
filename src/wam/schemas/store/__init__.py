"""The zarr v3 sample store: :class:`StoreWriter` appends episodes, :class:`SampleStore` reads them.

Layout of a store directory (a zarr v3 group on the local file system)::

    zarr.json             group attributes (below) + consolidated metadata of every array
    height/ normals/ ...  the arrays of :data:`wam.schemas.sample.ARRAYS`, sample axis 0, with
                          ``dimension_names``; one chunk length along the sample axis for all
    x/ y/                 coordinates of the ROI axes: cell centres in the ROI frame [m]
    episodes/             per-episode table: id, first_sample, n_samples, split, context columns
    stats.json            the norm's mergeable accumulator (histograms), named by the root
    .wam-writer.lock      flock of the (single) writer

Group attributes (as :attr:`SampleStore.attrs` gives them; stored flat, see
:mod:`wam.schemas.store.attributes`): ``schema_version``, ``domain``, ``resolution_m``, ``roi_size_m``,
``roi_cells``, ``roi_x_min_m``, ``roi_y_min_m``, ``bucket_capacity_m3`` (None when unknown),
``tau_h_m``, ``chunk_samples``, ``split`` (seed, fractions, method), ``norm`` (see
:mod:`wam.schemas.stats`), ``norm_accumulator_digest`` (names the accumulator in ``stats.json``),
``provenance`` (generator, version, config, seed, source files), ``context_fields`` and ``committed``
(``n_samples``, ``n_episodes``, ``last_episode``).

Crash safety. Every file is written atomically (:class:`~wam.schemas.atomic_store.AtomicLocalStore`).
A commit (of one episode, or of a batch of them: ``commit_every``) writes the episodes' samples and
table rows, and only then rewrites the root ``zarr.json`` in one atomic replace carrying the new
``committed`` marker, the updated norm and the consolidated metadata (so ``xarray.open_zarr`` and any
zarr reader also see exactly the committed samples); ``stats.json`` is written just before it and
keeps the accumulator the previous root names as well. Readers and the validator look at
``[0:committed]`` only, so a half-written episode is never visible; a resumed writer truncates the
arrays back to the marker (resetting the tail of the last partial chunk, so the chunks match those of
an uninterrupted run byte for byte). A store being created is built in a hidden sibling directory
and renamed into place, so it either does not exist or is a valid empty store.

Append cost. An append costs the same at any store size: the writer keeps the committed rows of each
array's last, partial chunk in memory and writes that chunk whole (no read and decode of the old
chunk), arrays grow a chunk at a time (each array's own ``zarr.json``, whose shape may run ahead of
the marker, is rewritten once per chunk and trimmed at :meth:`StoreWriter.close`), and the root
``zarr.json`` is dumped by the C JSON encoder. What is left per commit is re-encoding the partial
chunks and ~20 small file writes; ``commit_every`` spreads that over several episodes.

Remote stores. :func:`publish_store` uploads a committed store to an fsspec URL (the root
``zarr.json`` last) and :meth:`SampleStore.open` reads one (:mod:`wam.schemas.store.remote`).

Concurrency. zarr is only safe when writers touch distinct chunks; appends share the last chunk, so
one writer holds an exclusive lock and a second one fails with :class:`~wam.errors.StoreError`.
Parallel generation sends finished episodes to that one writer, which appends them in episode-id
order, so the bytes do not depend on the number of workers; the workers cast, check and digest their
episodes first (:func:`prepare_episode`), so the writer is left with zarr and the statistics' merge.

Example::

    with StoreWriter(path, domain="minslope", roi_cells=50, bucket_capacity_m3=6.0, tau_h_m=0.02,
                     provenance={"generator": "wam.datagen.minslope", "seed": 0}) as w:
        for eid in range(100):
            if eid not in w.committed_episodes:
                w.append_episode(eid, simulate(eid), context={"geometry_id": "cone-3"})
    s = SampleStore.open(path)
    x = s.read("height", slice(0, 64)); train = s.split_indices("train")
"""

from __future__ import annotations

from wam.schemas.store.layout import (
    EPISODE_COLUMNS,
    EPISODE_GROUP,
    KNOWN_SCHEMA_VERSIONS,
    sample_chunk_length,
)
from wam.schemas.store.prepare import PreparedEpisode, prepare_episode
from wam.schemas.store.reader import SampleStore
from wam.schemas.store.remote import publish_store
from wam.schemas.store.reorder import EpisodeReorderBuffer
from wam.schemas.store.resplit import resplit
from wam.schemas.store.writer import StoreWriter

__all__ = [
    "EPISODE_COLUMNS",
    "EPISODE_GROUP",
    "KNOWN_SCHEMA_VERSIONS",
    "EpisodeReorderBuffer",
    "PreparedEpisode",
    "SampleStore",
    "StoreWriter",
    "prepare_episode",
    "publish_store",
    "resplit",
    "sample_chunk_length",
]
