"""``wam bench data``: samples/s a torch DataLoader reads from a store through :class:`SampleDataset`."""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("bench", "data")
HELP = "samples/s of a torch DataLoader over a store split (chunk-ordered; optionally random order too)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("store", help="sample store directory")
    parser.add_argument("--split", default="train", choices=("train", "val", "test"), help="split to read")
    parser.add_argument("--inputs", default="H+N+A", help="input channel subset")
    parser.add_argument("--batch-size", type=options.count(1), default=32, help="samples per batch")
    parser.add_argument("--workers", type=options.count(0), default=2, help="DataLoader worker processes")
    parser.add_argument("--window-chunks", type=options.count(1), default=4,
                        help="store chunks shuffled together")
    parser.add_argument("--seconds", type=options.positive, default=20.0,
                        help="stop timing after this long [s]")
    parser.add_argument("--random", action="store_true",
                        help="also time a plain shuffled DataLoader (random order: a chunk decoded per miss)")


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (the joined DataLoader workers)."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _rate(make_loader, seconds: float) -> tuple[float, int, float]:
    """``(samples/s, samples timed, CPU microseconds per sample)`` over whole epochs until ``seconds``
    have passed. The first batch, which waits for the workers to start, is not timed; the CPU time
    (of all processes, start-up included) is per sample delivered."""
    import gc
    import time

    cpu0 = _cpu_s()
    loader = make_loader()
    sampler = loader.batch_sampler or loader.sampler
    n, total, t0, epoch = 0, 0, None, 0
    while t0 is None or time.perf_counter() - t0 < seconds:
        if hasattr(sampler, "set_epoch"):
            sampler.set_epoch(epoch)
        for batch in loader:
            total += len(batch["x"])
            if t0 is None:
                t0 = time.perf_counter()
                continue
            n += len(batch["x"])
            if time.perf_counter() - t0 > seconds:
                break
        epoch += 1
    dt = time.perf_counter() - t0
    del loader, batch  # joins the workers, so their CPU time is counted
    gc.collect()
    return n / dt, n, 1e6 * (_cpu_s() - cpu0) / total


def run(args: argparse.Namespace) -> int:
    import os

    import torch

    from wam.datasets.torch_dataset import SampleDataset
    from wam.errors import InputError

    if args.workers < 0 or args.batch_size < 1:
        raise InputError("--workers must be >= 0 and --batch-size >= 1")
    ds = SampleDataset(args.store, args.split, inputs=args.inputs)
    if len(ds) < 2 * args.batch_size:
        raise InputError(f"{args.store}: the {args.split} split has {len(ds)} samples, "
                         "fewer than two batches")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"DataLoader over {args.store} ({args.split}, {len(ds)} samples, {ds.chunk_samples} per chunk), "
          f"batch {args.batch_size}, {args.workers} workers, {os.cpu_count()} CPUs, load average {load:.1f}:")
    persistent = {"persistent_workers": True} if args.workers else {}
    rate, n, cpu = _rate(lambda: ds.loader(batch_size=args.batch_size, num_workers=args.workers,
                                           window_chunks=args.window_chunks, **persistent), args.seconds)
    print(f"  chunk-ordered: {rate:.0f} samples/s ({n} timed; {cpu:.0f} us CPU per sample)")
    if args.random:
        plain = SampleDataset(args.store, args.split, inputs=args.inputs)
        rate, n, cpu = _rate(lambda: torch.utils.data.DataLoader(
            plain, batch_size=args.batch_size, shuffle=True, num_workers=args.workers, **persistent),
            args.seconds)
        print(f"  random order:  {rate:.0f} samples/s ({n} timed; {cpu:.0f} us CPU per sample)")
    return 0
