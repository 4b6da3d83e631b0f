"""An episode made ready for the store where it was simulated, so the single writer only appends.

The writer's per-episode work before zarr (casting to the schema dtypes, the value invariants, the
content digests and the normalization moments) is most of its CPU time. :func:`prepare_episode` does
it in the process that made the samples (a generator's worker), and
:meth:`~wam.schemas.store.StoreWriter.append_episodes` takes the result as it takes raw samples: the
same checks, the same bytes, but in parallel over the workers instead of in the one writer.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from wam.errors import InputError
from wam.schemas.digest import sample_digests
from wam.schemas.invariants import check_samples
from wam.schemas.stats import NORM_INPUTS, NormMoments
from wam.schemas.store.coerce import coerce_samples

__all__ = ["PreparedEpisode", "prepare_episode"]


@dataclass(frozen=True)
class PreparedEpisode:
    """One episode's checked samples (schema dtypes, with ``digest``; no ``split``) and their moments.

    Attributes:
        episode_id: The episode the samples belong to.
        data: The schema arrays except ``split``, plus ``digest``.
        moments: The samples' normalization moments (added to the store's statistics if it is train).
        roi_cells: R the samples were checked against.
        bucket_capacity_m3: C the volume bound was checked against (None: unknown).
    """

    episode_id: int
    data: Mapping[str, np.ndarray]
    moments: NormMoments
    roi_cells: int
    bucket_capacity_m3: float | None

    @property
    def n_samples(self) -> int:
        return int(self.data["height"].shape[0])

    def check_for(self, episode_id: int, *, roi_cells: int, bucket_capacity_m3: float | None,
                  where: str) -> None:
        """Refuse the episode in a store it was not checked for."""
        if int(episode_id) != self.episode_id:
            raise InputError(f"{where}: samples prepared as episode {self.episode_id}")
        if (int(roi_cells), bucket_capacity_m3) != (self.roi_cells, self.bucket_capacity_m3):
            raise InputError(
                f"{where}: samples prepared for R = {self.roi_cells}, C = {self.bucket_capacity_m3} m^3; "
                f"the store has R = {roi_cells}, C = {bucket_capacity_m3} m^3"
            )


def prepare_episode(
    samples: Mapping[str, np.ndarray],
    episode_id: int,
    *,
    roi_cells: int,
    bucket_capacity_m3: float | None,
    where: str | None = None,
) -> PreparedEpisode:
    """Cast, check and digest one episode's samples for a store of ``roi_cells`` and capacity C.

    Args:
        samples: As for :meth:`~wam.schemas.store.StoreWriter.append_episode`.
        episode_id: The episode's id (int32).
        roi_cells: The store's R.
        bucket_capacity_m3: The store's C [m^3], or None when unknown.
        where: How errors name the episode (default ``"episode ID"``).

    Raises:
        InputError: a missing, extra, misshaped or mistyped array, or a broken invariant.
    """
    eid = int(episode_id)
    where = where or f"episode {eid}"
    data = coerce_samples(samples, eid, roi_cells=int(roi_cells), where=where)
    violations = check_samples(data, bucket_capacity_m3=bucket_capacity_m3)
    if violations:
        found = "; ".join(str(v) for v in violations)
        raise InputError(f"{where}: {found} (indices within the episode)")
    data["digest"] = sample_digests(data)
    moments = NormMoments.of(**{name: data[name] for name in NORM_INPUTS})
    return PreparedEpisode(eid, data, moments, int(roi_cells),
                           None if bucket_capacity_m3 is None else float(bucket_capacity_m3))
