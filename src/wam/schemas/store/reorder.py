"""Episodes finished out of order by parallel workers, appended in a fixed order."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from wam.errors import StoreError
from wam.schemas.store.writer import StoreWriter

__all__ = ["EpisodeReorderBuffer"]

class EpisodeReorderBuffer:
    """Append episodes finished out of order (parallel workers) in a fixed order, so bytes never depend on
    the number of workers or their timing.

    Args:
        writer: The store's single writer.
        episode_ids: The order in which episodes must be appended (already committed ones are skipped).
        batch: Commit once at least this many episodes are ready in order (the last commit may be smaller).

    Example::

        buf = EpisodeReorderBuffer(writer, range(n_episodes), batch=8)
        for eid, samples, context in pool.imap_unordered(simulate, buf.pending):
            buf.push(eid, samples, context=context)
        buf.flush()
    """

    def __init__(self, writer: StoreWriter, episode_ids: Sequence[int], *, batch: int = 1) -> None:
        self.writer = writer
        done = writer.committed_episodes
        self._order = [int(e) for e in episode_ids if int(e) not in done]
        self._next = 0  # position in _order of the next episode to append
        self._held: dict[int, tuple] = {}
        self._ready: list[tuple] = []
        self.batch = max(1, int(batch))

    @property
    def pending(self) -> list[int]:
        """Episode ids still to be pushed or appended, in append order."""
        return [e for e in self._order[self._next :] if e not in self._held]

    def push(self, episode_id: int, samples: Mapping[str, np.ndarray], *, context=None, split=None) -> int:
        """Hand over a finished episode; returns how many episodes were committed by this call."""
        return self._take(episode_id, (samples, context, split))

    def skip(self, episode_id: int) -> int:
        """Hand over a listed episode that finished with nothing to store (a simulator dropped it), so
        the episodes after it are not held back; returns how many episodes were committed by this call."""
        return self._take(episode_id, None)

    def _take(self, episode_id: int, entry: tuple | None) -> int:
        eid = int(episode_id)
        if eid not in self._order[self._next :] or eid in self._held:
            raise StoreError(
                f"{self.writer.path}: episode {eid} is not expected (already pushed or not listed)"
            )
        self._held[eid] = entry
        while self._next < len(self._order) and self._order[self._next] in self._held:
            e = self._order[self._next]
            held = self._held.pop(e)
            if held is not None:
                self._ready.append((e, *held))
            self._next += 1
        if len(self._ready) >= self.batch or (self._next == len(self._order) and self._ready):
            return self.flush()
        return 0

    def flush(self) -> int:
        """Commit the episodes that are ready (in order); returns their number."""
        ready, self._ready = self._ready, []
        if ready:
            self.writer.append_episodes(
                [r[0] for r in ready],
                [r[1] for r in ready],
                contexts=[r[2] for r in ready],
                splits=[r[3] for r in ready],
            )
        return len(ready)
