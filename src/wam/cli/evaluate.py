"""``wam evaluate``: metrics of a trained run on a split of a store, written as JSON."""

from __future__ import annotations

import argparse
import json

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = "evaluate"
HELP = "evaluate a trained run on a store split (metrics JSON; --latency also times the model)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN",
                        help="run folder written by `wam train`, or a released model's name (`wam fetch`)")
    parser.add_argument("--data", default=None, help="store (default: the one the run was trained on)")
    parser.add_argument("--split", default="test", choices=("test", "val", "train"), help="split to evaluate")
    options.add_device(parser)
    parser.add_argument("--batch-size", type=options.count(1), default=256, help="samples per forward pass")
    parser.add_argument("--out", default=None, help="JSON path (default RUN/metrics_<split>.json; for a "
                        "released model ./NAME-metrics_<split>.json, its fetched copy stays as released)")
    parser.add_argument("--latency", action=argparse.BooleanOptionalAction, default=False,
                        help="also time batch-1 and batch-5 forwards (the tables' latency columns; on a CPU "
                        "this takes longer than the metrics); off by default")
    parser.add_argument("--png", metavar="FILE", default=None,
                        help="also draw predicted beside true delta_h for --samples samples of the split")
    parser.add_argument("--samples", type=options.count(1), default=4, metavar="K",
                        help="samples to draw with --png")
    options.add_quiet(parser, help="print nothing but errors (the metrics JSON is still written)")
    parser.add_argument("--skip-checks", action="store_true", help="use a store its checks refuse")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from wam.errors import InputError
    from wam.release.fetch import resolve_artefact
    from wam.schemas.validate import check_store
    from wam.train.checkpoint import check_run_folder
    from wam.train.config import TrainConfig
    from wam.train.evaluate import evaluate_run, metrics_path

    run = check_run_folder(resolve_artefact(args.run_dir))  # before its config is read for the store's path
    released = run != Path(args.run_dir)
    data = args.data or TrainConfig.load(run / "config.json")[0].data
    if released and args.data is None and "://" not in data and not Path(data).exists():
        raise InputError(f"{args.run_dir}: a released model; the store it was trained on ({data}) is not "
                         "on this machine: name a store with --data")
    out = args.out or (Path(f"{args.run_dir}-metrics_{args.split}.json") if released
                       else metrics_path(run, args.split))
    if not args.skip_checks:
        check_store(data, for_training=False)

    record = evaluate_run(run, data=data, split=args.split, device=args.device,
                          batch_size=args.batch_size, out=out, latency=args.latency)
    say = (lambda _s: None) if args.quiet else print
    keys = ("model", "inputs", "domain", "split", "split_n", "terrain_mae_m", "changed_mae_m", "changed_iou",
            "volume_mae_m3", "latency_b1_ms", "latency_b5_ms", "device")
    say(json.dumps({k: record.get(k) for k in keys}, indent=2))
    say(f"wrote {out}")
    if args.png:
        from wam.schemas.store import SampleStore
        from wam.train.device import get_device
        from wam.train.picture import draw_predictions

        store = SampleStore.open(data)
        drawn = draw_predictions(run, store, args.split, args.png, samples=args.samples,
                                 device=get_device(args.device))
        say(f"wrote {args.png} (samples {drawn})")
    return 0
