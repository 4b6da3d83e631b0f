"""``wam plan tune-lookahead``: choose wam-lookahead's options on validation piles (never test piles)."""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("plan", "tune-lookahead")
HELP = "closed loops of greedy wam and a grid of wam-lookahead options on validation piles"
DESCRIPTION = (
    HELP + ". Each option set runs its own resumable `plan evaluate` journal under --out on the "
    "validation configurations; the summary ranks them by completed episodes, then mean scoops and mean "
    "load, with better/worse counts paired against greedy wam, and writes tuning.md and tuning.json."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--proposal", required=True, help="proposal-model run")
    parser.add_argument("--world-model", required=True, help="world-model run")
    parser.add_argument("--out", required=True, help="output folder (resumes)")
    parser.add_argument("--episodes", type=int, default=8, help="validation episodes")
    parser.add_argument("--depths", default="2,3", help="look-ahead depths to try (comma-separated)")
    parser.add_argument("--widths", default="2,3", help="candidates expanded per level to try")
    parser.add_argument("--discounts", default="0.9", help="discounts of later loads to try")
    parser.add_argument("--access-weights", default="0.1", help="accessible-volume weights to try")
    parser.add_argument("--lookahead", default=None, help="other wam-lookahead options, held fixed")
    parser.add_argument("--max-scoops", type=options.count(1), default=1600, help="scoop limit of an episode")
    parser.add_argument("--workers", type=options.count(1), default=None,
                        help="episode processes (default: the CPU count)")
    options.add_device(parser)
    options.add_time_budget(parser, help="wall seconds in all (rerun to resume)")


def _values(text: str, conv, flag: str) -> list:
    from wam.errors import InputError

    try:
        out = [conv(v) for v in text.split(",") if v.strip()]
    except ValueError as err:
        raise InputError(f"{flag}: {err}") from err
    if not out:
        raise InputError(f"{flag}: no values")
    return out


def run(args: argparse.Namespace) -> int:
    import itertools
    import json
    import time
    from pathlib import Path

    import numpy as np

    from wam.plan.evaluate import EvalSettings, evaluate, load_results
    from wam.plan.lookahead import LookaheadConfig
    from wam.plan.table_v import paired_n10

    grid = list(itertools.product(_values(args.depths, int, "--depths"),
                                  _values(args.widths, int, "--widths"),
                                  _values(args.discounts, float, "--discounts"),
                                  _values(args.access_weights, float, "--access-weights")))
    base = (args.lookahead + ",") if args.lookahead else ""
    labels = {"wam": None}
    for d, w, g, a in grid:
        text = f"{base}depth={d},width={w},discount={g},access_weight={a}"
        LookaheadConfig.parse(text)  # every option set is checked before any episode runs
        labels[f"d{d}-w{w}-g{g}-a{a}"] = text
    out = Path(args.out)
    t0 = time.perf_counter()
    complete = True
    results = {}
    for label, text in labels.items():
        left = None if args.time_budget_s is None else args.time_budget_s - (time.perf_counter() - t0)
        policy = "wam" if text is None else "wam-lookahead"
        settings = EvalSettings(proposal=args.proposal, world_model=args.world_model, device=args.device,
                                episodes=args.episodes, max_scoops=args.max_scoops, lookahead=text,
                                split="validation")
        if left is None or left > 0:
            summary = evaluate([policy], out_dir=out / label, settings=settings, workers=args.workers,
                               time_budget_s=left, progress=False)
            complete &= summary["complete"]
        else:
            complete = False
        rs = load_results(out / label / "episodes.jsonl")
        for r in rs:
            r.policy = label
        results[label] = [r for r in rs if r.episode < args.episodes]
    rows = []
    for label, rs in results.items():
        if not rs:
            continue
        pair = paired_n10(results["wam"] + rs, label, "wam") if label != "wam" else None
        rows.append({
            "options": label, "lookahead": labels[label], "episodes": len(rs),
            "success": sum(r.success for r in rs),
            "mean_scoops": float(np.mean([r.n_scoops for r in rs])),
            "mean_load_m3": float(np.mean([r.mean_load_m3 for r in rs])),
            "decision_ms_median": float(np.median([r.timing_ms.get("total", {}).get("median", np.nan)
                                                   for r in rs])),
            "better_than_wam": pair["a_better"] if pair else None,
            "worse_than_wam": pair["b_better"] if pair else None,
        })
    rows.sort(key=lambda r: (-r["success"], r["mean_scoops"], -r["mean_load_m3"]))
    lines = [f"validation episodes: {args.episodes}, scoop limit {args.max_scoops}",
             "| options | success | mean scoops | mean load (m^3) | decision ms | better / worse than wam |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        bw = "-" if r["better_than_wam"] is None else f"{r['better_than_wam']} / {r['worse_than_wam']}"
        lines.append(f"| {r['options']} | {r['success']}/{r['episodes']} | {r['mean_scoops']:.1f} | "
                     f"{r['mean_load_m3']:.2f} | {r['decision_ms_median']:.1f} | {bw} |")
    best = next((r for r in rows if r["lookahead"] is not None), None)
    if best is not None:
        lines.append(f"\nbest look-ahead options: --lookahead {best['lookahead']}")
    (out / "tuning.md").write_text("\n".join(lines) + "\n")
    (out / "tuning.json").write_text(json.dumps({"rows": rows, "complete": complete}, indent=1))
    print("\n".join(lines))
    return 0 if complete else 3
