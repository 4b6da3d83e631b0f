"""Normalization statistics of a store, from its training split only (numpy, no torch).

They belong to the store layer: the writer keeps them current at every commit and the validator
recomputes them; the datasets layer only reads the finished ``norm``.

The world model's six input channels are centred and scaled channel-wise; its targets are scaled by
``s_H`` (terrain change) and ``s_V`` (loaded volume), paper eq. (wm-normalization):

- ``mean``/``std`` of ``height, normal_x, normal_y, normal_z, sweep, dig_depth`` over valid train cells
  (population std, ddof 0);
- ``s_H``: the 99th percentile of ``|delta_h|`` over valid train cells [m];
- ``s_V``: the bucket capacity [m^3] when known, else the 99th percentile of the train volumes that
  carry a label (``volume_valid``).

The writer keeps them current at every commit through a mergeable :class:`NormAccumulator`:
per-channel (count, mean, M2) merged with Chan's parallel update (stable where plain sums of squares
would cancel), and sparse histograms of ``|delta_h|`` and of volumes on fine log-spaced bins, whose
percentile is exact to within a bin ratio of 1.004 (relative error < 0.5 %). The accumulator
serialises to plain JSON (:meth:`NormAccumulator.to_dict`) so it can live in the store's attributes.
The costly part of adding samples, their moments and histograms (:meth:`NormMoments.of`), can run
where the samples are made (a generator's worker process); the writer then only merges them
(:meth:`NormAccumulator.add_moments`), to the same floats as adding the arrays there.

:func:`compute_norm` builds the same statistics from scratch over arrays (chunk by chunk through
:meth:`NormAccumulator.add`), which the validator uses to check the stored ``norm`` and
:func:`wam.schemas.store.resplit` uses after changing the split.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from wam.schemas.digest import digest_sum

__all__ = [
    "CHANNELS",
    "HIST_BIN_RATIO",
    "HIST_HIGH",
    "HIST_LOW",
    "NORM_INPUTS",
    "LogHistogram",
    "NormAccumulator",
    "NormMoments",
    "compute_norm",
    "norm_close",
]

CHANNELS: tuple[str, ...] = ("height", "normal_x", "normal_y", "normal_z", "sweep", "dig_depth")
# The schema arrays the statistics are computed from (the arguments of NormAccumulator.add).
NORM_INPUTS: tuple[str, ...] = (
    "height", "normals", "sweep", "dig_depth", "delta_h", "valid", "volume", "volume_valid", "digest",
)

# Log-spaced bins from HIST_LOW to HIST_HIGH (values below HIST_LOW fall in a [0, HIST_LOW) bin, values
# above HIST_HIGH in the last bin). A ratio of 1.004 bounds the relative error of a percentile by 0.4 %.
HIST_LOW = 1e-6
HIST_HIGH = 1e4
HIST_BIN_RATIO = 1.004
_N_LOG_BINS = math.ceil(math.log(HIST_HIGH / HIST_LOW) / math.log(HIST_BIN_RATIO))
_LOG_RATIO = math.log(HIST_BIN_RATIO)
_DIGEST_MOD = 1 << 64


@dataclass
class LogHistogram:
    """Counts of non-negative values on log-spaced bins; bin 0 is ``[0, HIST_LOW)``.

    Bin ``b >= 1`` covers ``[HIST_LOW * r**(b-1), HIST_LOW * r**b)`` with ``r = HIST_BIN_RATIO``.
    """

    counts: dict[int, int] = field(default_factory=dict)

    @staticmethod
    def bin_index(values: np.ndarray) -> np.ndarray:
        v = np.asarray(values, dtype=np.float64)
        idx = np.zeros(v.shape, dtype=np.int64)
        pos = v >= HIST_LOW
        idx[pos] = np.floor(np.log(v[pos] / HIST_LOW) / _LOG_RATIO).astype(np.int64) + 1
        return np.minimum(idx, _N_LOG_BINS)

    def add(self, values: np.ndarray) -> None:
        """Count the finite ``values`` (>= 0); non-finite ones are left out (a validator reports them)."""
        values = np.asarray(values)
        values = values[np.isfinite(values)]
        if values.size == 0:
            return
        bins, counts = np.unique(self.bin_index(values), return_counts=True)
        for b, c in zip(bins.tolist(), counts.tolist(), strict=True):
            self.counts[b] = self.counts.get(b, 0) + c

    def merge(self, other: LogHistogram) -> None:
        for b, c in other.counts.items():
            self.counts[b] = self.counts.get(b, 0) + c

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def percentile(self, q: float) -> float | None:
        """The ``q``-th percentile (0..100), numpy's linear convention between order statistics.

        Each order statistic is placed inside its bin as if the bin's values were spread evenly in log,
        so it is within the bin ratio (0.4 %) of the true value.
        """
        n = self.total
        if n == 0:
            return None
        rank = q / 100.0 * (n - 1)
        k = math.floor(rank)
        lower = self._order_statistic(k)
        if k + 1 >= n or rank == k:
            return lower
        return lower + (rank - k) * (self._order_statistic(k + 1) - lower)

    def _order_statistic(self, k: int) -> float:
        cum = 0
        for b in sorted(self.counts):
            c = self.counts[b]
            if cum + c > k:
                frac = (k - cum + 0.5) / c
                if b == 0:
                    return frac * HIST_LOW
                return HIST_LOW * HIST_BIN_RATIO ** (b - 1 + frac)
            cum += c
        raise IndexError(f"order statistic {k} beyond {cum} values")

    def to_dict(self) -> dict:
        keys = sorted(self.counts)
        return {"bins": keys, "counts": [self.counts[k] for k in keys]}

    @classmethod
    def from_dict(cls, d: Mapping) -> LogHistogram:
        return cls({int(b): int(c) for b, c in zip(d["bins"], d["counts"], strict=True)})


def _moments(x: np.ndarray) -> tuple[int, float, float]:
    n = int(x.size)
    if n == 0:
        return 0, 0.0, 0.0
    x = x.astype(np.float64, copy=False)
    mean = float(x.mean())
    return n, mean, float(np.square(x - mean).sum())


@dataclass(frozen=True)
class NormMoments:
    """What a block of training samples adds to a :class:`NormAccumulator` (picklable, cheap to merge).

    Attributes:
        channels: Per channel (count, mean, M2) of the valid cells of the block.
        delta_h_hist, volume_hist: Histograms of the block's ``|delta_h|`` and labelled volumes.
        n_samples: Samples in the block.
        digest_sum: Sum of their content digests modulo 2**64.
    """

    channels: tuple[tuple[int, float, float], ...]
    delta_h_hist: LogHistogram
    volume_hist: LogHistogram
    n_samples: int
    digest_sum: int

    @classmethod
    def of(
        cls,
        *,
        height: np.ndarray,
        normals: np.ndarray,
        sweep: np.ndarray,
        dig_depth: np.ndarray,
        delta_h: np.ndarray,
        valid: np.ndarray,
        volume: np.ndarray,
        volume_valid: np.ndarray,
        digest: np.ndarray,
    ) -> NormMoments:
        """The moments of samples (schema arrays with a leading sample axis)."""
        mask = np.asarray(valid) == 1
        channels = (height, normals[:, 0], normals[:, 1], normals[:, 2], sweep, dig_depth)
        delta_h_hist, volume_hist = LogHistogram(), LogHistogram()
        delta_h_hist.add(np.abs(np.asarray(delta_h)[mask]))
        vmask = np.asarray(volume_valid) == 1
        volume_hist.add(np.maximum(np.asarray(volume)[vmask], 0.0))
        return cls(
            channels=tuple(_moments(np.asarray(arr)[mask]) for arr in channels),
            delta_h_hist=delta_h_hist,
            volume_hist=volume_hist,
            n_samples=int(np.shape(volume)[0]),
            digest_sum=digest_sum(digest),
        )


@dataclass
class NormAccumulator:
    """Mergeable sufficient statistics of the normalization over training samples.

    Attributes:
        count, mean, m2: Per-channel number of valid cells, running mean and sum of squared deviations.
        delta_h_hist: Histogram of ``|delta_h|`` [m] over valid cells.
        volume_hist: Histogram of labelled volumes [m^3].
        n_samples: Number of training samples added.
        digest_sum: Sum of the train samples' content digests modulo 2**64: the ``train_digest`` of the
            norm, which ties it to this store's train split (a norm copied from another store, or left
            from another split, does not match the ``digest`` array).
    """

    count: list[int] = field(default_factory=lambda: [0] * len(CHANNELS))
    mean: list[float] = field(default_factory=lambda: [0.0] * len(CHANNELS))
    m2: list[float] = field(default_factory=lambda: [0.0] * len(CHANNELS))
    delta_h_hist: LogHistogram = field(default_factory=LogHistogram)
    volume_hist: LogHistogram = field(default_factory=LogHistogram)
    n_samples: int = 0
    digest_sum: int = 0

    def _merge_channel(self, c: int, n_b: int, mean_b: float, m2_b: float) -> None:
        n_a = self.count[c]
        if n_b == 0:
            return
        n = n_a + n_b
        delta = mean_b - self.mean[c]
        self.mean[c] += delta * n_b / n
        self.m2[c] += m2_b + delta * delta * n_a * n_b / n
        self.count[c] = n

    def add(self, **arrays: np.ndarray) -> None:
        """Add training samples (the schema arrays of :data:`NORM_INPUTS`, leading sample axis)."""
        self.add_moments(NormMoments.of(**arrays))

    def add_moments(self, moments: NormMoments) -> None:
        """Add training samples by their :class:`NormMoments` (the same floats as :meth:`add`)."""
        for c, channel in enumerate(moments.channels):
            self._merge_channel(c, *channel)
        self.delta_h_hist.merge(moments.delta_h_hist)
        self.volume_hist.merge(moments.volume_hist)
        self.n_samples += moments.n_samples
        self.digest_sum = (self.digest_sum + moments.digest_sum) % _DIGEST_MOD

    def merge(self, other: NormAccumulator) -> None:
        for c in range(len(CHANNELS)):
            self._merge_channel(c, other.count[c], other.mean[c], other.m2[c])
        self.delta_h_hist.merge(other.delta_h_hist)
        self.volume_hist.merge(other.volume_hist)
        self.n_samples += other.n_samples
        self.digest_sum = (self.digest_sum + other.digest_sum) % _DIGEST_MOD

    def norm(self, *, bucket_capacity_m3: float | None, tau_h_m: float | None) -> dict:
        """The ``norm`` attribute: channel mean/std, ``s_H``, ``s_V`` (None where no train data yet)."""
        mean = [float(m) if n else None for m, n in zip(self.mean, self.count, strict=True)]
        std = [math.sqrt(m2 / n) if n else None for m2, n in zip(self.m2, self.count, strict=True)]
        if bucket_capacity_m3 is not None:
            s_v, s_v_source = float(bucket_capacity_m3), "capacity"
        else:
            s_v, s_v_source = self.volume_hist.percentile(99.0), "p99"
        return {
            "channels": list(CHANNELS),
            "mean": mean,
            "std": std,
            "s_H": self.delta_h_hist.percentile(99.0),
            "s_V": s_v,
            "s_V_source": s_v_source,
            "tau_h_m": None if tau_h_m is None else float(tau_h_m),
            "n_train_samples": self.n_samples,
            "train_digest": f"{self.digest_sum:016x}",
        }

    def to_dict(self) -> dict:
        return {
            "count": list(self.count),
            "mean": list(self.mean),
            "m2": list(self.m2),
            "delta_h_hist": self.delta_h_hist.to_dict(),
            "volume_hist": self.volume_hist.to_dict(),
            "n_samples": self.n_samples,
            "digest_sum": f"{self.digest_sum:016x}",
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> NormAccumulator:
        return cls(
            count=[int(v) for v in d["count"]],
            mean=[float(v) for v in d["mean"]],
            m2=[float(v) for v in d["m2"]],
            delta_h_hist=LogHistogram.from_dict(d["delta_h_hist"]),
            volume_hist=LogHistogram.from_dict(d["volume_hist"]),
            n_samples=int(d["n_samples"]),
            digest_sum=int(d["digest_sum"], 16),
        )


def compute_norm(
    read_block,
    n_samples: int,
    train_mask: np.ndarray,
    *,
    bucket_capacity_m3: float | None,
    tau_h_m: float | None,
    block: int = 128,
) -> tuple[dict, NormAccumulator]:
    """Normalization statistics from scratch over the training samples, ``block`` samples at a time.

    Args:
        read_block: ``read_block(name, start, stop) -> np.ndarray`` returning samples ``[start:stop]`` of a
            schema array (a dict of arrays works through ``lambda k, a, b: arrays[k][a:b]``).
        n_samples: Number of samples.
        train_mask: ``[n_samples]`` bool, True for training samples.
        bucket_capacity_m3: Heaped capacity C [m^3], or None when unknown.
        tau_h_m: The domain's changed-region threshold [m], copied into the result.
        block: Samples per read; bounds memory.

    Returns:
        The ``norm`` dict and the accumulator it came from.
    """
    train_mask = np.asarray(train_mask, dtype=bool)
    if train_mask.shape != (n_samples,):
        raise ValueError(f"train_mask must have shape ({n_samples},), got {train_mask.shape}")
    acc = NormAccumulator()
    for start in range(0, n_samples, block):
        stop = min(start + block, n_samples)
        sel = train_mask[start:stop]
        if not sel.any():
            continue
        arrays = {k: np.asarray(read_block(k, start, stop))[sel] for k in NORM_INPUTS}
        acc.add(**arrays)
    return acc.norm(bucket_capacity_m3=bucket_capacity_m3, tau_h_m=tau_h_m), acc


def norm_close(stored: Mapping, fresh: Mapping, *, rtol: float = 1e-4) -> list[str]:
    """Differences between a stored ``norm`` and a freshly computed one (empty when they agree).

    Means are compared relative to the channel's std (a mean near zero has no relative precision).
    """
    problems: list[str] = []
    for key in ("channels", "s_V_source", "n_train_samples", "train_digest"):
        if stored.get(key) != fresh.get(key):
            problems.append(f"{key}: stored {stored.get(key)!r}, from train split {fresh.get(key)!r}")

    def far(a, b, scale):
        if a is None or b is None:
            return (a is None) != (b is None)
        return not abs(float(a) - float(b)) <= rtol * scale + 1e-9

    f_mean, f_std = fresh.get("mean") or [], fresh.get("std") or []
    s_mean, s_std = stored.get("mean") or [], stored.get("std") or []
    if len(s_mean) != len(f_mean) or len(s_std) != len(f_std):
        problems.append("mean/std: wrong number of channels")
    else:
        for c, name in enumerate(CHANNELS[: len(f_mean)]):
            scale = abs(f_std[c] or 0.0) + abs(f_mean[c] or 0.0)
            if far(s_mean[c], f_mean[c], scale):
                problems.append(f"mean[{name}]: stored {s_mean[c]}, from train split {f_mean[c]}")
            if far(s_std[c], f_std[c], abs(f_std[c] or 0.0)):
                problems.append(f"std[{name}]: stored {s_std[c]}, from train split {f_std[c]}")
    for key in ("s_H", "s_V", "tau_h_m"):
        a, b = stored.get(key), fresh.get(key)
        if far(a, b, abs(b or 0.0)):
            problems.append(f"{key}: stored {a}, from train split {b}")
    return problems
