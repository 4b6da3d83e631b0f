"""Per-sample content digests: the same scoop stored twice (under two episode ids) has the same digest.

The digest of a sample is blake2b with an 8-byte output over the bytes of its
:data:`~wam.schemas.sample.CONTENT_ARRAYS` rows, in schema order, at the schema dtypes. The writer
stores it in the ``digest`` array; the validator recomputes it (a changed value is caught even where
a chunk's checksum was rewritten) and reports equal digests in different splits as leakage.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping

import numpy as np

from wam.schemas.sample import ARRAYS, CONTENT_ARRAYS

__all__ = ["digest_sum", "sample_digests"]


def sample_digests(samples: Mapping[str, np.ndarray]) -> np.ndarray:
    """``[n]`` uint64 digests of ``n`` samples (schema arrays with a leading sample axis)."""
    rows = [np.ascontiguousarray(samples[name], dtype=ARRAYS[name].dtype) for name in CONTENT_ARRAYS]
    n = rows[0].shape[0]
    out = np.empty(n, dtype=np.uint64)
    for i in range(n):
        h = hashlib.blake2b(digest_size=8)
        for row in rows:
            h.update(row[i])  # a C-contiguous row: hashed through the buffer protocol, no copy
        out[i] = int.from_bytes(h.digest(), "little")
    return out


def digest_sum(digests: np.ndarray) -> int:
    """Order-free fingerprint of a set of samples: the sum of their digests modulo 2**64."""
    return int(np.asarray(digests, dtype=np.uint64).sum(dtype=np.uint64))
