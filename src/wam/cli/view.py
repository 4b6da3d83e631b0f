"""``wam view STORE [--episode E ...] [--out FILE.rrd] [--spawn]``: scoops of a store in the Rerun viewer."""

from __future__ import annotations

import argparse
from pathlib import Path

COMMAND = "view"
HELP = "show episodes of a store in the Rerun viewer, or save them as an .rrd recording"
DESCRIPTION = (
    "Log the scoops of one or more episodes to a Rerun recording: per scoop the pre-scoop terrain as a "
    "mesh in the world (placed by roi_pose), the sweep outline, the cut floor (terrain minus dig depth "
    "over the sweep), the approach direction, height and delta_h as colour-mapped images, and the "
    "loaded volume and remaining ratio over the episode. Without --spawn the recording is saved to "
    "--out (default STORE_NAME-episode-E.rrd in the current folder); open it with `rerun FILE.rrd`."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="store directory")
    parser.add_argument("--episode", type=int, action="append", metavar="E",
                        help="episode id to show (repeatable; default: the first episode)")
    parser.add_argument("--out", metavar="FILE.rrd", help="save the recording to this file")
    parser.add_argument("--spawn", action="store_true", help="open a Rerun viewer and stream to it")


def run(args: argparse.Namespace) -> int:
    from wam.interop.recording import record_episodes
    from wam.schemas.store import SampleStore

    store = SampleStore.open(args.path)
    out = args.out
    if out is None and not args.spawn:
        ids = store.episodes_table()["id"]
        first = args.episode[0] if args.episode else int(ids[0]) if len(ids) else 0
        out = Path(f"{Path(args.path).resolve().name}-episode-{first}.rrd")
    written = record_episodes(store, episodes=args.episode, out=out, spawn=args.spawn)
    if written is not None:
        print(f"{written}: recording of episode(s) {args.episode or 'first'}; open it with `rerun {written}`")
    return 0
