"""Torch access to a sample store: normalized inputs, normalized targets, balanced sampling.

A world model sees six input channels per ROI cell: height, the three normal components, the sweep
mask and the dig depth, each zero-centred and scaled with the store's *train-split* statistics
(``store.norm``). Invalid cells (``valid == 0``) are set to 0 after normalization, so NaN never reaches
the network. Targets are ``delta_h / s_H`` (0 on invalid cells) and ``V / s_V`` (0 without label), with
the valid mask ``M_p`` and the volume-label flag ``r_i``.

Two ways to feed a trainer, with the same ``batches(order, batch_size=...)`` interface:

- :class:`ResidentSplit`: the split is normalized once and kept on the device (the GPU when there is
  one; inputs as bfloat16 there, which is what bf16 autocast feeds the first convolution anyway) and
  batches are gathered by index, with no DataLoader and no host round trip.
- :class:`StreamingSplit`: for a store too big for memory; the epoch's indices are grouped by store
  chunk, windows of chunks are read in a background thread and shuffled within the window.

:func:`open_split` picks one by the estimated footprint. :class:`SampleDataset` is a plain map-style
``torch.utils.data.Dataset`` for users who want a DataLoader: it decodes a whole store chunk at a time
and caches it, and its :meth:`~SampleDataset.loader` orders each epoch by chunk
(:class:`ChunkBatchSampler`) so every chunk is decoded once. It opens the store lazily, in each worker
process, because zarr 3 does not survive ``fork`` with an open store.
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import threading
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from wam.datasets.channels import INPUT_SETS, channel_indices
from wam.errors import InputError, StoreError
from wam.schemas.stats import CHANNELS

# Smallest terrain-change scale that normalizes anything [m] (one micron).
MIN_S_H_M = 1e-6

# Arrays a split needs from the store.
_READ = ("height", "normals", "sweep", "dig_depth", "delta_h", "valid", "volume", "volume_valid")

__all__ = [
    "CHANNELS",
    "INPUT_SETS",
    "Batch",
    "ChunkBatchSampler",
    "Normalization",
    "ResidentSplit",
    "SampleDataset",
    "StreamingSplit",
    "balanced_indices",
    "channel_indices",
    "normalize_inputs",
    "open_split",
    "prediction_inputs",
    "shard_indices",
    "split_bytes",
]



@dataclass(frozen=True)
class Normalization:
    """The normalization of one domain, fixed from its training split.

    Attributes:
        mean: Per-channel mean of the six input channels (units of each channel).
        std: Per-channel standard deviation of the six input channels.
        s_h_m: Terrain-change scale s_H, metres (99th percentile of |delta_h| on train).
        s_v_m3: Loaded-volume scale s_V, m^3 (the calibrated bucket capacity when known).
        tau_h_m: Changed-region threshold tau_H, metres.
    """

    mean: tuple[float, ...]
    std: tuple[float, ...]
    s_h_m: float
    s_v_m3: float
    tau_h_m: float

    @classmethod
    def from_store(cls, store: Any) -> Normalization:
        """Read ``store.norm`` (and ``tau_h_m`` from the norm or the store attributes)."""
        norm = dict(store.norm or {})
        attrs = dict(getattr(store, "attrs", {}) or {})
        tau = norm.get("tau_h_m", attrs.get("tau_h_m"))
        where = getattr(store, "path", "store")
        try:
            return cls.from_dict({**norm, "tau_h_m": tau})
        except (KeyError, TypeError, ValueError) as err:
            raise StoreError(f"{where}: normalization attributes incomplete or invalid ({err})") from err

    @classmethod
    def from_dict(cls, d: dict) -> Normalization:
        """From a store's ``norm`` dict or a checkpoint's ``norm.json``."""
        missing = [k for k in ("mean", "std") if d.get(k) is None or None in d[k]]
        alias = {"s_H": "s_h_m", "s_V": "s_v_m3"}
        missing += [k for k in ("s_H", "s_V", "tau_h_m")
                    if d.get(k) is None and d.get(alias.get(k, k)) is None]
        if missing:
            raise ValueError(f"no training-split statistics for {', '.join(missing)}")
        channels = tuple(d.get("channels", CHANNELS))
        if channels != CHANNELS:
            raise ValueError(f"channels {channels} != {CHANNELS}")
        mean = tuple(float(v) for v in d["mean"])
        std = tuple(float(v) for v in d["std"])
        s_h = float(d.get("s_H", d.get("s_h_m")))
        s_v = float(d.get("s_V", d.get("s_v_m3")))
        tau = float(d["tau_h_m"])
        if len(mean) != 6 or len(std) != 6:
            raise ValueError("mean and std need 6 values")
        if not all(math.isfinite(v) for v in (*mean, *std, s_h, s_v, tau)) or s_h <= 0 or s_v <= 0 or tau < 0:
            raise ValueError(f"non-finite or non-positive scales (s_H={s_h}, s_V={s_v}, tau_h_m={tau})")
        if s_h < MIN_S_H_M:
            # A train split without terrain change would blow every target up by 1 / s_H.
            raise ValueError(f"s_H = {s_h:.3g} m: the train split shows no terrain change (< {MIN_S_H_M} m)")
        return cls(mean, std, s_h, s_v, tau)

    def to_dict(self) -> dict:
        """JSON form, in the store's key names (``s_H``, ``s_V``) plus the channel names."""
        d = asdict(self)
        return {"channels": list(CHANNELS), "mean": list(d["mean"]), "std": list(d["std"]),
                "s_H": self.s_h_m, "s_V": self.s_v_m3, "tau_h_m": self.tau_h_m}

    @property
    def tau_n(self) -> float:
        """tau_H in normalized terrain-change units (tau_H / s_H), the loss's threshold."""
        return self.tau_h_m / self.s_h_m

    def safe_std(self) -> np.ndarray:
        # A constant channel (say nz on a flat test store) has std 0; scale it by 1 instead of inf.
        std = np.asarray(self.std, dtype=np.float32)
        return np.where(std > 1e-8, std, 1.0).astype(np.float32)


def prediction_inputs(inputs: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    """``(height, normals, sweep, dig_depth, valid)`` of a world model's candidates, batched.

    ``inputs`` holds numpy arrays ``height`` ``[B,R,R]`` (m), ``normals`` ``[B,3,R,R]``, ``sweep``,
    ``dig_depth`` (m) and ``valid`` (``[B,R,R]``), or one candidate without the batch axis.

    Raises:
        InputError: an array is missing.
    """
    try:
        arrays = tuple(np.asarray(inputs[k]) for k in ("height", "normals", "sweep", "dig_depth", "valid"))
    except KeyError as err:
        raise InputError(f"world model inputs: missing {err.args[0]!r}") from err
    if arrays[0].ndim == 2:  # one candidate
        arrays = tuple(a[None] for a in arrays)
    return arrays


def normalize_inputs(
    height: np.ndarray,
    normals: np.ndarray,
    sweep: np.ndarray,
    dig_depth: np.ndarray,
    valid: np.ndarray,
    *,
    norm: Normalization,
    channels: Sequence[int] = INPUT_SETS["H+N+A"],
    source: str = "inputs",
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Stack and normalize the input channels of a batch: ``[B, C, R, R]`` float32, 0 on invalid cells.

    Args:
        height: ``[B, R, R]`` metres, NaN where invalid.
        normals: ``[B, 3, R, R]``, NaN where invalid.
        sweep: ``[B, R, R]`` 0/1.
        dig_depth: ``[B, R, R]`` metres.
        valid: ``[B, R, R]`` 0/1 mask M_p.
        norm: The domain's normalization.
        channels: Which of :data:`CHANNELS` to keep, in order.
        source: Name used in error messages (the store path, say).
        out: Optional preallocated ``[B, C, R, R]`` float32 buffer to fill.

    Raises:
        InputError: On shape mismatch, or a non-finite value on a valid cell.
    """
    height = np.asarray(height)
    b, r1, r2 = height.shape
    if normals.shape != (b, 3, r1, r2) or sweep.shape != height.shape or dig_depth.shape != height.shape \
            or valid.shape != height.shape:
        raise InputError(f"{source}: input shapes disagree: height {height.shape}, normals {normals.shape}, "
                         f"sweep {sweep.shape}, dig_depth {dig_depth.shape}, valid {valid.shape}")
    mean = np.asarray(norm.mean, dtype=np.float32)
    std = norm.safe_std()
    x = out if out is not None else np.empty((b, len(channels), r1, r2), dtype=np.float32)
    mask = np.asarray(valid).astype(bool)
    for k, c in enumerate(channels):
        if c == 0:
            raw = height
        elif c <= 3:
            raw = normals[:, c - 1]
        elif c == 4:
            raw = sweep
        else:
            raw = dig_depth
        np.subtract(raw, mean[c], out=x[:, k], dtype=np.float32)
        x[:, k] /= std[c]
        bad = mask & ~np.isfinite(x[:, k])
        if bad.any():
            first = int(np.argwhere(bad.any(axis=(1, 2)))[0, 0])
            raise InputError(f"{source}: non-finite {CHANNELS[c]} on a valid cell (batch sample {first})")
        # Invalid cells carry no information: 0 after normalization, never NaN.
        x[:, k][~mask] = 0.0
    return x


def normalize_targets(
    delta_h: np.ndarray, valid: np.ndarray, volume: np.ndarray, volume_valid: np.ndarray, *,
    norm: Normalization, source: str = "targets",
) -> tuple[np.ndarray, np.ndarray]:
    """``(delta_h / s_H with 0 on invalid cells, V / s_V with 0 where r_i = 0)``, float32."""
    mask = valid.astype(bool)
    dh = np.where(mask, delta_h / np.float32(norm.s_h_m), np.float32(0)).astype(np.float32)
    if not np.isfinite(dh).all():
        raise InputError(f"{source}: non-finite delta_h on a valid cell")
    r = volume_valid.astype(bool)
    vol = np.where(r, volume / np.float32(norm.s_v_m3), np.float32(0)).astype(np.float32)
    if not np.isfinite(vol).all():
        raise InputError(f"{source}: non-finite volume on a labelled sample")
    return dh, vol


@dataclass
class Batch:
    """One training batch, on the device.

    Attributes:
        x: ``[B, C, R, R]`` float32 normalized inputs.
        delta_h: ``[B, R, R]`` float32 normalized terrain change, 0 on invalid cells.
        valid: ``[B, R, R]`` bool valid mask M_p.
        volume: ``[B]`` float32 normalized loaded volume, 0 without label.
        volume_valid: ``[B]`` bool r_i.
        index: ``[B]`` int64 positions within the split (store index = ``split.store_index[index]``).
    """

    x: torch.Tensor
    delta_h: torch.Tensor
    valid: torch.Tensor
    volume: torch.Tensor
    volume_valid: torch.Tensor
    index: torch.Tensor


def balanced_indices(groups: np.ndarray, *, num_samples: int | None = None,
                     rng: np.random.Generator) -> np.ndarray:
    """One epoch's sample order, with every group (episode, pile, event) equally represented.

    Each of the G groups gets ``num_samples / G`` draws (the remainder goes to randomly chosen
    groups); within a group the draws walk a fresh permutation of its members, cycling when the group
    is smaller than its quota. So small groups are revisited and large ones subsampled without
    duplicates, and each group is exactly as likely as any other. The result is shuffled.

    Args:
        groups: ``[N]`` group id of each sample.
        num_samples: Epoch length; default N.
        rng: Random generator (seeded by the caller; epochs differ by drawing from it).
    """
    groups = np.asarray(groups)
    n = len(groups)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    num = n if num_samples is None else int(num_samples)
    ids, inverse = np.unique(groups, return_inverse=True)
    g = len(ids)
    quota = np.full(g, num // g, dtype=np.int64)
    quota[rng.choice(g, size=num - int(quota.sum()), replace=False)] += 1
    members = np.argsort(inverse, kind="stable")
    starts = np.concatenate([[0], np.cumsum(np.bincount(inverse, minlength=g))])
    out = np.empty(num, dtype=np.int64)
    pos = 0
    for k in range(g):
        q = int(quota[k])
        if q == 0:
            continue
        own = members[starts[k]:starts[k + 1]]
        reps = -(-q // len(own))
        draw = np.concatenate([rng.permutation(own) for _ in range(reps)])[:q]
        out[pos:pos + q] = draw
        pos += q
    return rng.permutation(out)


def shard_indices(order: np.ndarray, *, rank: int, world_size: int) -> np.ndarray:
    """This rank's share of an epoch order (DistributedSampler style: equal length, strided)."""
    if world_size <= 1:
        return order
    per = len(order) // world_size
    return order[rank::world_size][:per]


def split_bytes(n: int, roi_cells: int, channels: int, *, input_bytes: int) -> int:
    """Device memory a resident split needs: inputs, fp32 targets, bool mask, volumes."""
    pixels = n * roi_cells * roi_cells
    return pixels * (channels * input_bytes + 4 + 1) + n * 9


def _store_name(store: Any) -> str:
    return str(getattr(store, "path", "store"))


def _read_block(store: Any, idx: np.ndarray) -> dict[str, np.ndarray]:
    return {name: np.asarray(store.read(name, idx)) for name in _READ}


def _prepare(arrays: dict[str, np.ndarray], *, norm: Normalization, channels: Sequence[int],
             source: str) -> tuple[np.ndarray, ...]:
    x = normalize_inputs(arrays["height"], arrays["normals"], arrays["sweep"], arrays["dig_depth"],
                         arrays["valid"], norm=norm, channels=channels, source=source)
    dh, vol = normalize_targets(arrays["delta_h"], arrays["valid"], arrays["volume"],
                                arrays["volume_valid"], norm=norm, source=source)
    return x, dh, arrays["valid"].astype(bool), vol, arrays["volume_valid"].astype(bool)


class _SplitBase:
    """What both split kinds share: which samples, their groups, the normalization."""

    def __init__(self, store: Any, split: str, *, inputs: str, norm: Normalization | None,
                 device: torch.device | str):
        self.store = store
        self.split = split
        self.inputs = inputs
        self.channels = channel_indices(inputs)
        self.norm = norm or Normalization.from_store(store)
        self.device = torch.device(device)
        self.store_index = np.sort(np.asarray(store.split_indices(split), dtype=np.int64))
        self.roi_cells = int(store.roi_cells)
        self.groups = np.asarray(store.read("episode", self.store_index)) if len(self.store_index) else \
            np.zeros(0, dtype=np.int32)

    def __len__(self) -> int:
        return len(self.store_index)

    @property
    def in_channels(self) -> int:
        return len(self.channels)

    def epoch_order(self, *, rng: np.random.Generator, balanced: bool = True) -> np.ndarray:
        """Positions within the split for one epoch: group-balanced, or a plain permutation."""
        if balanced:
            return balanced_indices(self.groups, rng=rng)
        return rng.permutation(len(self))


class ResidentSplit(_SplitBase):
    """A split normalized once and held on ``device``; batches are gathered there by index.

    Args:
        store: An open ``SampleStore``.
        split: ``"train"``, ``"val"`` or ``"test"``.
        inputs: Input subset name (:data:`INPUT_SETS`).
        norm: Normalization; default the store's.
        device: Where the tensors live.
        input_dtype: Storage dtype of the inputs; default bfloat16 on CUDA (lossless with respect to
            bf16 autocast, which casts the first convolution's input to bf16), float32 elsewhere.
        block: Samples read and normalized per step while loading (bounds host memory).
        workers: Threads reading and normalizing blocks at once (zarr's decoding and numpy's
            arithmetic mostly release the GIL); default one per core, at most 4. At most
            ``workers + 1`` blocks are in flight; a 4096-sample ROI-10 block is 0.27 GB as read and
            0.30 GB normalized.
    """

    def __init__(self, store: Any, split: str, *, inputs: str = "H+N+A", norm: Normalization | None = None,
                 device: torch.device | str = "cpu", input_dtype: torch.dtype | None = None,
                 block: int = 4096, workers: int | None = None):
        super().__init__(store, split, inputs=inputs, norm=norm, device=device)
        if input_dtype is None:
            input_dtype = torch.bfloat16 if self.device.type == "cuda" else torch.float32
        n, r, c = len(self), self.roi_cells, self.in_channels
        dev = self.device
        self.x = torch.empty((n, c, r, r), dtype=input_dtype, device=dev)
        self.delta_h = torch.empty((n, r, r), dtype=torch.float32, device=dev)
        self.valid = torch.empty((n, r, r), dtype=torch.bool, device=dev)
        self.volume = torch.empty((n,), dtype=torch.float32, device=dev)
        self.volume_valid = torch.empty((n,), dtype=torch.bool, device=dev)
        source = _store_name(store)

        def load(start: int) -> tuple[int, tuple[np.ndarray, ...]]:
            idx = self.store_index[start:start + block]
            return start, _prepare(_read_block(store, idx), norm=self.norm, channels=self.channels,
                                   source=f"{source} ({split} samples {idx[0]}..{idx[-1]})")

        def put(start: int, parts: tuple[np.ndarray, ...]) -> None:
            sl = slice(start, start + len(parts[0]))
            for dst, src in zip((self.x, self.delta_h, self.valid, self.volume, self.volume_valid), parts,
                                strict=True):
                dst[sl] = torch.from_numpy(src).to(dev, non_blocking=False)

        starts = list(range(0, n, block))
        workers = max(1, min(4, os.cpu_count() or 1) if workers is None else int(workers))
        if workers == 1 or len(starts) == 1:
            for start in starts:
                put(*load(start))
            return
        from concurrent.futures import ThreadPoolExecutor

        # A window of workers + 1 blocks: the host never holds the whole split at once.
        window = workers + 1
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="resident-load") as pool:
            pending = [pool.submit(load, s) for s in starts[:window]]
            for i in range(len(starts)):
                put(*pending[i].result())
                pending[i] = None
                if i + window < len(starts):
                    pending.append(pool.submit(load, starts[i + window]))

    def gather(self, pos: torch.Tensor | np.ndarray) -> Batch:
        """The batch at split positions ``pos``."""
        if isinstance(pos, np.ndarray):
            pos = torch.from_numpy(pos)
        pos = pos.to(self.device, non_blocking=True)
        return Batch(self.x[pos].float(), self.delta_h[pos], self.valid[pos], self.volume[pos],
                     self.volume_valid[pos], pos)

    def batches(self, order: np.ndarray, *, batch_size: int, drop_last: bool = False,
                rng: np.random.Generator | None = None) -> Iterator[Batch]:
        """Batches in the given order (``rng`` is unused here; the order is already shuffled)."""
        del rng
        order_t = torch.from_numpy(np.ascontiguousarray(order, dtype=np.int64)).to(self.device)
        stop = len(order) - (len(order) % batch_size if drop_last else 0)
        for start in range(0, stop, batch_size):
            yield self.gather(order_t[start:start + batch_size])


class StreamingSplit(_SplitBase):
    """A split read from the store as training goes, for stores larger than memory.

    An epoch order (with repeats, from balanced sampling) is regrouped by store chunk: windows of
    ``window_chunks`` chunks are read (once per distinct sample) and normalized in a background
    thread while the previous window trains, and the window's draws are shuffled before batching.

    Args:
        store: An open ``SampleStore``.
        split: Split name.
        inputs: Input subset name.
        norm: Normalization; default the store's.
        device: Where batches go.
        window_chunks: Store chunks per read window (the shuffle horizon).
        prefetch: Windows read ahead.
    """

    def __init__(self, store: Any, split: str, *, inputs: str = "H+N+A", norm: Normalization | None = None,
                 device: torch.device | str = "cpu", window_chunks: int = 8, prefetch: int = 2):
        super().__init__(store, split, inputs=inputs, norm=norm, device=device)
        try:
            self.chunk = int(store.array("height").chunks[0])
        except (AttributeError, KeyError, TypeError):
            self.chunk = 1024
        self.window_chunks = max(1, int(window_chunks))
        self.prefetch = max(1, int(prefetch))

    def _windows(self, order: np.ndarray, rng: np.random.Generator | None) -> list[np.ndarray]:
        chunk_of = self.store_index[order] // self.chunk
        chunks = np.unique(chunk_of)
        if rng is not None:
            chunks = rng.permutation(chunks)
        out = []
        for k in range(0, len(chunks), self.window_chunks):
            sel = np.isin(chunk_of, chunks[k:k + self.window_chunks])
            out.append(order[sel])
        return out

    def _load(self, draws: np.ndarray, rng: np.random.Generator | None):
        uniq, inverse = np.unique(draws, return_inverse=True)
        parts = _prepare(_read_block(self.store, self.store_index[uniq]), norm=self.norm,
                         channels=self.channels, source=_store_name(self.store))
        perm = rng.permutation(len(draws)) if rng is not None else np.arange(len(draws))
        return [torch.from_numpy(p) for p in parts], inverse[perm], draws[perm]

    def batches(self, order: np.ndarray, *, batch_size: int, drop_last: bool = False,
                rng: np.random.Generator | None = None) -> Iterator[Batch]:
        """Batches covering ``order`` (regrouped by chunk; shuffled within windows when ``rng``)."""
        windows = self._windows(np.asarray(order, dtype=np.int64), rng)
        q: queue.Queue = queue.Queue(maxsize=self.prefetch)
        sentinel = object()
        # The loader thread owns its own generator so batches are reproducible for a given rng.
        wrng = np.random.default_rng(rng.integers(2**63)) if rng is not None else None

        def worker():
            try:
                for w in windows:
                    q.put(self._load(w, wrng))
            except BaseException as err:  # surfaced in the consumer
                q.put(err)
            q.put(sentinel)

        thread = threading.Thread(target=worker, daemon=True)
        thread.start()
        pending: list = []
        pin = self.device.type == "cuda"
        while True:
            item = q.get()
            if item is sentinel:
                break
            if isinstance(item, BaseException):
                raise item
            pending.append(item)
            tensors, local, pos = item
            stop = len(local) - (len(local) % batch_size if drop_last else 0)
            for start in range(0, stop, batch_size):
                sel = torch.from_numpy(local[start:start + batch_size])
                x, dh, valid, vol, vv = (t[sel] for t in tensors)
                if pin:
                    x, dh, valid, vol, vv = (t.pin_memory() for t in (x, dh, valid, vol, vv))
                dev = self.device
                yield Batch(x.to(dev, non_blocking=True), dh.to(dev, non_blocking=True),
                            valid.to(dev, non_blocking=True), vol.to(dev, non_blocking=True),
                            vv.to(dev, non_blocking=True),
                            torch.from_numpy(pos[start:start + batch_size]).to(dev))
            pending.clear()
        thread.join()


def open_split(store: Any, split: str, *, inputs: str = "H+N+A", device: torch.device | str = "cpu",
               norm: Normalization | None = None, mode: str = "auto",
               memory_fraction: float = 0.6) -> ResidentSplit | StreamingSplit:
    """A split of ``store`` as a :class:`ResidentSplit` when it fits, else a :class:`StreamingSplit`.

    Args:
        store: An open ``SampleStore``.
        split: Split name.
        inputs: Input subset name.
        device: Training device.
        norm: Normalization; default the store's.
        mode: ``"auto"``, ``"resident"`` or ``"stream"``.
        memory_fraction: Share of the free device (or host) memory a resident split may take.
    """
    if mode not in ("auto", "resident", "stream"):
        raise InputError(f"unknown data mode {mode!r}: expected auto, resident or stream")
    device = torch.device(device)
    if mode == "auto":
        n = len(np.asarray(store.split_indices(split)))
        per = 2 if device.type == "cuda" else 4
        need = split_bytes(n, int(store.roi_cells), len(channel_indices(inputs)), input_bytes=per)
        if device.type == "cuda":
            free, _ = torch.cuda.mem_get_info(device)
        else:
            free = _host_available_bytes()
        mode = "resident" if need <= memory_fraction * free else "stream"
    cls = ResidentSplit if mode == "resident" else StreamingSplit
    return cls(store, split, inputs=inputs, norm=norm, device=device)


def _host_available_bytes() -> int:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2


class SampleDataset(torch.utils.data.Dataset):
    """Map-style dataset over one split of a store, for use with a DataLoader.

    A store chunk holds ``store.chunk_samples`` samples (128 at R = 50) of every array, and reading one
    sample decodes its whole chunk of each of the 8 arrays. So the dataset decodes and normalizes a
    whole chunk at a time and keeps the last ``cache_chunks`` chunks, and :meth:`loader` (or a
    :class:`ChunkBatchSampler`) orders an epoch chunk by chunk, shuffled across chunks and within
    windows of chunks, with each DataLoader worker reading its own chunks: every chunk is decoded once
    per epoch. Any other sampler still gives correct items, decoding a chunk per cache miss.

    The store is opened on first access in each process (zarr 3 must not be forked while open).
    Items are dicts of tensors: ``x`` ``[C, R, R]``, ``delta_h`` ``[R, R]``, ``valid``, ``volume``,
    ``volume_valid``, ``index`` (store index).

    Args:
        path: Store path.
        split: Split name.
        inputs: Input subset name.
        cache_chunks: Decoded chunks kept per process (at least a sampler window plus one, so a batch
            that spans two windows does not decode a chunk twice).
    """

    def __init__(self, path: str | os.PathLike, split: str = "train", *, inputs: str = "H+N+A",
                 cache_chunks: int = 8):
        self.path = os.fspath(path)
        self.split = split
        self.channels = channel_indices(inputs)
        store = self._open()
        self.norm = Normalization.from_store(store)
        self.store_index = np.sort(np.asarray(store.split_indices(split), dtype=np.int64))
        self.groups = np.asarray(store.read("episode", self.store_index))
        self.chunk_samples = int(store.chunk_samples)
        # Store chunk of each split position; positions of one chunk are contiguous (the index is sorted).
        self.chunk_of = self.store_index // self.chunk_samples
        self.cache_chunks = max(1, int(cache_chunks))
        self._store = None  # reopened lazily in each worker
        self._pid: int | None = None
        self._cache: OrderedDict[int, tuple[int, tuple[np.ndarray, ...]]] = OrderedDict()

    def _open(self):
        from wam.schemas.store import SampleStore

        return SampleStore.open(self.path)

    def __len__(self) -> int:
        return len(self.store_index)

    def _decoded(self, chunk: int) -> tuple[int, tuple[np.ndarray, ...]]:
        """``(first split position, normalized arrays)`` of the split's samples in store chunk ``chunk``."""
        hit = self._cache.get(chunk)
        if hit is not None:
            self._cache.move_to_end(chunk)
            return hit
        if self._store is None or self._pid != os.getpid():
            self._store, self._pid = self._open(), os.getpid()
        lo, hi = np.searchsorted(self.chunk_of, [chunk, chunk + 1])
        idx = self.store_index[lo:hi]
        # One contiguous read per array (whole chunks decode once); rows of other splits are dropped.
        rows = slice(int(idx[0]), int(idx[-1]) + 1)
        keep = idx - idx[0]
        whole = len(keep) == rows.stop - rows.start
        arrays = {}
        for name in _READ:
            block = self._store.read(name, rows)
            arrays[name] = block if whole else block[keep]
        parts = _prepare(arrays, norm=self.norm, channels=self.channels,
                         source=f"{self.path} (samples {rows.start}..{rows.stop - 1})")
        self._cache[chunk] = (int(lo), parts)
        if len(self._cache) > self.cache_chunks:
            self._cache.popitem(last=False)
        return int(lo), parts

    def __getitem__(self, i: int | Sequence[int] | np.ndarray) -> dict[str, torch.Tensor]:
        """The item at split position ``i``, or the stacked batch at positions ``i`` (a sequence)."""
        if np.ndim(i) == 0:
            return {k: v[0] for k, v in self.batch([int(i)]).items()}
        return self.batch(i)

    def __getitems__(self, positions: Sequence[int]) -> list[dict[str, torch.Tensor]]:
        """The items at ``positions`` (a DataLoader's batched fetch: gathered once, then split)."""
        b = self.batch(positions)
        return [{k: v[j] for k, v in b.items()} for j in range(len(b["index"]))]

    def batch(self, positions: Sequence[int] | np.ndarray) -> dict[str, torch.Tensor]:
        """The stacked batch at split ``positions``: ``x`` ``[B, C, R, R]``, ``delta_h``, ``valid``
        ``[B, R, R]``, ``volume``, ``volume_valid``, ``index`` ``[B]``, gathered chunk by chunk."""
        pos = np.asarray(positions, dtype=np.int64).reshape(-1)
        n = len(self)
        if pos.size and (pos.min() < -n or pos.max() >= n):
            raise IndexError(f"{self.path}: positions out of range for the {self.split} split ({n} samples)")
        pos = pos % n if n else pos
        chunk = self.chunk_of[pos]
        out: list[np.ndarray] | None = None
        for c in np.unique(chunk):
            sel = np.flatnonzero(chunk == c)
            lo, parts = self._decoded(int(c))
            if out is None:
                out = [np.empty((len(pos), *p.shape[1:]), dtype=p.dtype) for p in parts]
            for dst, src in zip(out, parts, strict=True):
                dst[sel] = src[pos[sel] - lo]
        if out is None:  # no positions
            r, ch = self._shape()
            out = [np.zeros((0, ch, r, r), np.float32), np.zeros((0, r, r), np.float32),
                   np.zeros((0, r, r), bool), np.zeros(0, np.float32), np.zeros(0, bool)]
        keys = ("x", "delta_h", "valid", "volume", "volume_valid")
        batch = {k: torch.from_numpy(a) for k, a in zip(keys, out, strict=True)}
        batch["index"] = torch.from_numpy(self.store_index[pos])
        return batch

    def _shape(self) -> tuple[int, int]:
        if self._store is None or self._pid != os.getpid():
            self._store, self._pid = self._open(), os.getpid()
        return int(self._store.roi_cells), len(self.channels)

    def loader(self, *, batch_size: int = 32, num_workers: int = 2, shuffle: bool = True, seed: int = 0,
               window_chunks: int = 4, drop_last: bool = False, **kwargs: Any) -> torch.utils.data.DataLoader:
        """A DataLoader of stacked batches that reads every chunk once per epoch.

        Its sampler is a :class:`ChunkBatchSampler` (call ``loader.sampler.set_epoch(e)`` for a new
        shuffle each epoch) and each of its elements is fetched as one :meth:`batch`, so no per-sample
        collation. Workers are forked where the platform allows it (each opens its own store).
        ``kwargs`` go to the DataLoader (``pin_memory``, ``persistent_workers``, ...).
        """
        self.cache_chunks = max(self.cache_chunks, int(window_chunks) + 1)
        sampler = ChunkBatchSampler(self.chunk_of, batch_size=batch_size, shuffle=shuffle, seed=seed,
                                    window_chunks=window_chunks, streams=max(1, int(num_workers)),
                                    drop_last=drop_last)
        # batch_size=None: each sampler element (a list of positions) is one dataset[...] call.
        return torch.utils.data.DataLoader(self, sampler=sampler, batch_size=None,
                                           num_workers=int(num_workers), **kwargs)

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_store"] = None
        state["_pid"] = None
        state["_cache"] = OrderedDict()
        return state


class ChunkBatchSampler(torch.utils.data.Sampler):
    """Batches of split positions ordered by store chunk, so each chunk is decoded once per epoch.

    An epoch shuffles the chunk order, groups chunks into windows of ``window_chunks`` and shuffles the
    positions within each window (the shuffle horizon: ``window_chunks`` x chunk samples). Windows are
    dealt to ``streams`` streams (each to the one with fewest samples so far), each stream is cut into
    batches, and the streams' batches are interleaved (stream 0's first batch, stream 1's first, ...).
    A DataLoader with ``streams`` workers hands batch ``b`` to worker ``b % num_workers``, so each
    worker reads only its own chunks (until the shortest stream ends: the last window or so is
    shared). Every position appears exactly once per epoch; each stream's last batch may be short
    (dropped with ``drop_last``).

    Args:
        chunk_of: ``[N]`` store chunk of each position, non-decreasing (``SampleDataset.chunk_of``).
        batch_size: Samples per batch.
        shuffle: Shuffle chunks and positions (off: store order).
        seed: Seed of the shuffle; epoch ``e`` uses ``(seed, e)`` (see :meth:`set_epoch`).
        window_chunks: Chunks shuffled together.
        streams: Independent chunk streams: the DataLoader's ``num_workers`` (1 without workers).
        drop_last: Drop each stream's short last batch.
    """

    def __init__(self, chunk_of: np.ndarray, *, batch_size: int, shuffle: bool = True, seed: int = 0,
                 window_chunks: int = 4, streams: int = 1, drop_last: bool = False):
        if int(batch_size) < 1:
            raise InputError(f"batch_size must be >= 1, got {batch_size}")
        self.chunk_of = np.asarray(chunk_of, dtype=np.int64)
        self.batch_size = int(batch_size)
        self.shuffle = bool(shuffle)
        self.seed = int(seed)
        self.window_chunks = max(1, int(window_chunks))
        self.streams = max(1, int(streams))
        self.drop_last = bool(drop_last)
        self.epoch = 0
        self._memo: tuple[int, list[np.ndarray]] | None = None
        self._chunks, starts = np.unique(self.chunk_of, return_index=True)
        self._bounds = np.append(starts, len(self.chunk_of))

    def set_epoch(self, epoch: int) -> None:
        """Use epoch ``epoch``'s shuffle on the next iteration."""
        self.epoch = int(epoch)

    def _stream_positions(self) -> list[np.ndarray]:
        if self._memo is not None and self._memo[0] == self.epoch:
            return self._memo[1]
        rng = np.random.default_rng([self.seed, self.epoch])
        order = rng.permutation(len(self._chunks)) if self.shuffle else np.arange(len(self._chunks))
        w = self.window_chunks
        windows = [order[k:k + w] for k in range(0, len(order), w)]
        streams: list[list[np.ndarray]] = [[] for _ in range(self.streams)]
        sizes = np.zeros(self.streams, dtype=np.int64)
        for window in windows:
            pos = np.concatenate([np.arange(self._bounds[c], self._bounds[c + 1]) for c in window])
            k = int(np.argmin(sizes))  # the emptiest stream: streams end at about the same batch
            streams[k].append(rng.permutation(pos) if self.shuffle else pos)
            sizes[k] += len(pos)
        out = [np.concatenate(s) if s else np.zeros(0, dtype=np.int64) for s in streams]
        self._memo = (self.epoch, out)
        return out

    def _batches(self, positions: np.ndarray) -> list[list[int]]:
        b = self.batch_size
        stop = len(positions) - (len(positions) % b if self.drop_last else 0)
        return [positions[k:k + b].tolist() for k in range(0, stop, b)]

    def _stream_batches(self) -> list[list[list[int]]]:
        return [self._batches(p) for p in self._stream_positions()]

    def __iter__(self) -> Iterator[list[int]]:
        for round_ in itertools.zip_longest(*self._stream_batches()):
            yield from (batch for batch in round_ if batch is not None)

    def __len__(self) -> int:
        return sum(len(b) for b in self._stream_batches())
