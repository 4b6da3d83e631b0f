"""Table V reporting: the per-episode table, Table V, the paired N10 comparisons and their plots.

The runner (:mod:`wam.plan.evaluate`) writes ``episodes.jsonl``; everything here reads finished
:class:`~wam.plan.closed_loop.EpisodeResult` rows and writes, in ``out_dir``:

- ``episodes.csv``: the per-episode table (success, N10, scoops, terminal residual, mean load, decision ms);
- ``table5.csv`` / ``table5.md``: success, mean N10 over successes (failures right-censored, counted
  apart), mean terminal residual % and mean load over all episodes, per policy;
- ``progress.md``: every policy after the same number of scoops K (the fewest any episode ran):
  remaining volume, mean load and decision time, what a run too short to reach the threshold shows;
- ``paired.json``: the paired N10 comparison of WAM with Diffusion-direct (and of Geometric-5+WM with
  Geometric-heuristic);
- ``paired_n10.png`` (WAM vs diffusion-direct), ``paired_n10_A_vs_B.png`` for the other pairs, and
  ``residual_vs_scoops.png``.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from wam.plan.closed_loop import EpisodeResult

__all__ = ["DISPLAY_NAMES", "PAIRS", "equal_scoops_table", "paired_n10", "plot_paired_n10",
           "plot_residual_curves", "table_v", "write_outputs"]

DISPLAY_NAMES = {
    "diffusion-direct": "Diffusion-direct",
    "wam": "Diffusion-5+WM",
    "geometric-heuristic": "Geometric-heuristic",
    "geometric-wm": "Geometric-5+WM",
    "sac": "SAC",
    "wam-lookahead": "Diffusion-5+WM look-ahead",
}
PAIRS = (("wam", "diffusion-direct"), ("geometric-wm", "geometric-heuristic"), ("wam", "sac"),
         ("wam-lookahead", "wam"), ("wam-lookahead", "sac"))


def table_v(results: Sequence[EpisodeResult], *, policies: Sequence[str] | None = None) -> list[dict]:
    """One row per policy: success count, mean N10 over successes, right-censored failures, mean
    terminal residual [%] and mean load [m^3] over all episodes, and the median decision time [ms]."""
    policies = list(policies or dict.fromkeys(r.policy for r in results))
    rows = []
    for p in policies:
        rs = [r for r in results if r.policy == p]
        if not rs:
            continue
        n10 = [r.n10 for r in rs if r.success]
        ms = [r.timing_ms.get("total", {}).get("median", math.nan) for r in rs]
        rows.append(
            {
                "policy": p,
                "name": DISPLAY_NAMES.get(p, p),
                "episodes": len(rs),
                "success": len(n10),
                "censored": len(rs) - len(n10),
                "mean_n10": float(np.mean(n10)) if n10 else math.nan,
                "terminal_residual_pct": float(np.mean([100.0 * r.terminal_residual for r in rs])),
                "mean_load_m3": float(np.mean([r.mean_load_m3 for r in rs])),
                "mean_scoops": float(np.mean([r.n_scoops for r in rs])),
                "decision_ms_median": float(np.nanmedian(ms)) if np.isfinite(ms).any() else math.nan,
                "fallback_fraction": float(
                    sum(r.sources.get("geometric-fallback", 0) for r in rs)
                    / max(sum(r.n_scoops for r in rs), 1)
                ),
            }
        )
    return rows


def equal_scoops_table(
    results: Sequence[EpisodeResult], *, policies: Sequence[str] | None = None
) -> tuple[int, list[dict]]:
    """Every policy after the same number of scoops K, the fewest any episode ran (so all compare).

    Returns:
        K and one row per policy: episodes, mean remaining volume after K scoops [%], mean load over
        the first K scoops [m^3], median decision time [ms] and the episodes that reached the threshold.
    """
    k = min((r.n_scoops for r in results), default=0)
    policies = list(policies or dict.fromkeys(r.policy for r in results))
    rows = []
    for p in policies:
        rs = [r for r in results if r.policy == p]
        if not rs or k == 0:
            continue
        ms = [r.timing_ms.get("total", {}).get("median", math.nan) for r in rs]
        rows.append({
            "policy": p,
            "name": DISPLAY_NAMES.get(p, p),
            "episodes": len(rs),
            "remaining_pct": float(np.mean([100.0 * r.remaining[k - 1] for r in rs])),
            "mean_load_m3": float(np.mean([np.mean(r.volumes_m3[:k]) for r in rs])),
            "decision_ms_median": float(np.nanmedian(ms)) if np.isfinite(ms).any() else math.nan,
            "reached": sum(r.success for r in rs),
        })
    return k, rows


def paired_n10(results: Sequence[EpisodeResult], a: str, b: str) -> dict | None:
    """Paired comparison of policy ``a`` against ``b`` on the episodes both ran.

    A pair is won by the policy with the smaller N10; a success beats a failure (the failure's N10 is
    right-censored above its scoop count); two failures are undecided. The N10 reduction is given over
    the pairs where both succeeded, and the signed-rank test (scipy's Wilcoxon) on those pairs.
    """
    ra = {r.episode: r for r in results if r.policy == a}
    rb = {r.episode: r for r in results if r.policy == b}
    eps = sorted(set(ra) & set(rb))
    if not eps:
        return None
    a_better = b_better = ties = undecided = 0
    na, nb = [], []
    for e in eps:
        x, y = ra[e], rb[e]
        if x.success and y.success:
            na.append(x.n10)
            nb.append(y.n10)
            if x.n10 < y.n10:
                a_better += 1
            elif x.n10 > y.n10:
                b_better += 1
            else:
                ties += 1
        elif x.success:
            a_better += 1
        elif y.success:
            b_better += 1
        else:
            undecided += 1
    out = {
        "a": a,
        "b": b,
        "pairs": len(eps),
        "both_success": len(na),
        "a_better": a_better,
        "b_better": b_better,
        "ties": ties,
        "both_failed": undecided,
    }
    if na:
        na_, nb_ = np.asarray(na, float), np.asarray(nb, float)
        out["mean_n10_a_both"] = float(na_.mean())
        out["mean_n10_b_both"] = float(nb_.mean())
        out["n10_reduction_pct_both"] = float(100.0 * (nb_.mean() - na_.mean()) / nb_.mean())
        out["median_paired_reduction_pct"] = float(np.median(100.0 * (nb_ - na_) / nb_))
        diff = nb_ - na_
        if len(diff) >= 5 and np.any(diff != 0):
            from scipy.stats import wilcoxon

            out["wilcoxon_p"] = float(wilcoxon(na_, nb_).pvalue)
    sa = [r.n10 for r in ra.values() if r.success]
    sb = [r.n10 for r in rb.values() if r.success]
    if sa and sb:
        out["table_n10_reduction_pct"] = float(100.0 * (np.mean(sb) - np.mean(sa)) / np.mean(sb))
    return out


# ---------------------------------------------------------------------------------------- plots
def plot_paired_n10(
    results: Sequence[EpisodeResult], path: str | Path, *, a: str = "wam", b: str = "diffusion-direct"
) -> Path | None:
    """Scatter of paired N10 (x: ``b``, y: ``a``); failures drawn at their censoring count, hollow."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ra = {r.episode: r for r in results if r.policy == a}
    rb = {r.episode: r for r in results if r.policy == b}
    eps = sorted(set(ra) & set(rb))
    if not eps:
        return None
    x = np.array([rb[e].n_scoops for e in eps], float)
    y = np.array([ra[e].n_scoops for e in eps], float)
    both = np.array([ra[e].success and rb[e].success for e in eps])
    fig, ax = plt.subplots(figsize=(4.2, 4.0))
    lim = [0.0, 1.05 * max(x.max(), y.max(), 1.0)]
    ax.plot(lim, lim, "k--", lw=0.8, label="equal N10")
    ax.scatter(x[both], y[both], s=18, label="both succeed")
    if (~both).any():
        ax.scatter(x[~both], y[~both], s=24, facecolors="none", edgecolors="C3", label="censored (a failure)")
    ax.set_xlim(lim)
    ax.set_ylim(lim)
    ax.set_xlabel(f"{DISPLAY_NAMES.get(b, b)} N10 [scoops]")
    ax.set_ylabel(f"{DISPLAY_NAMES.get(a, a)} N10 [scoops]")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("Paired N10 per test episode", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def plot_residual_curves(
    results: Sequence[EpisodeResult], path: str | Path, *, threshold: float = 0.10
) -> Path | None:
    """Residual pile volume [%] against scoop count, one thin line per episode, coloured by policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not results:
        return None
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    policies = list(dict.fromkeys(r.policy for r in results))
    for k, p in enumerate(policies):
        first = True
        for r in (r for r in results if r.policy == p):
            if not r.remaining:
                continue
            ax.plot(
                np.arange(1, len(r.remaining) + 1),
                100.0 * np.asarray(r.remaining),
                color=f"C{k}",
                lw=0.6,
                alpha=0.5,
                label=DISPLAY_NAMES.get(p, p) if first else None,
            )
            first = False
    ax.axhline(100.0 * threshold, color="k", ls="--", lw=0.8)
    ax.set_xlabel("scoops executed")
    ax.set_ylabel("residual pile volume [%]")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def _fmt(v, spec):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def write_outputs(
    results: Sequence[EpisodeResult],
    out_dir: str | Path,
    *,
    policies: Sequence[str] | None = None,
    meta: dict | None = None,
) -> dict:
    """Write the per-episode CSV, Table V (csv, md), the paired comparisons and the plots."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = sorted(results, key=lambda r: (r.policy, r.episode))
    with open(out / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "policy",
                "episode",
                "seed",
                "success",
                "n10",
                "n_scoops",
                "terminal_residual_pct",
                "mean_load_m3",
                "fallback_decisions",
                "decision_ms_median",
                "wall_s",
            ]
        )
        for r in results:
            w.writerow(
                [
                    r.policy,
                    r.episode,
                    r.seed,
                    int(r.success),
                    "" if r.n10 is None else r.n10,
                    r.n_scoops,
                    f"{100 * r.terminal_residual:.3f}",
                    f"{r.mean_load_m3:.4f}",
                    r.sources.get("geometric-fallback", 0),
                    f"{r.timing_ms.get('total', {}).get('median', math.nan):.3f}",
                    f"{r.wall_s:.2f}",
                ]
            )
    rows = table_v(results, policies=policies)
    with open(out / "table5.csv", "w", newline="") as f:
        if rows:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    lines = [
        "| Policy | Success | Mean N10 | Terminal resid. (%) | Mean load (m^3) | Decision ms (median) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['success']}/{r['episodes']} | {_fmt(r['mean_n10'], '.1f')} | "
            f"{r['terminal_residual_pct']:.2f} | {r['mean_load_m3']:.2f} | "
            f"{_fmt(r['decision_ms_median'], '.1f')} |"
        )
    pairs = [p for p in (paired_n10(results, a, b) for a, b in PAIRS) if p is not None]
    if pairs:
        lines.append("")
        for p in pairs:
            red = _fmt(p.get("n10_reduction_pct_both"), ".1f")
            lines.append(
                f"- {DISPLAY_NAMES.get(p['a'], p['a'])} vs {DISPLAY_NAMES.get(p['b'], p['b'])}: "
                f"better in {p['a_better']}/{p['pairs']} paired episodes, worse in {p['b_better']}, "
                f"{p['both_failed']} both failed; N10 reduction over the {p['both_success']} pairs "
                f"both completed: {'n/a' if red == '-' else red + '%'}"
                + (f" (Wilcoxon p = {p['wilcoxon_p']:.2g})" if "wilcoxon_p" in p else "")
            )
    (out / "table5.md").write_text("\n".join(lines) + "\n")
    k, progress = equal_scoops_table(results, policies=policies)
    episodes = sorted({r.episode for r in results})
    text = [f"Short run: {len(episodes)} test episode(s) per policy, compared after the first {k} scoops of "
            "each. Success and N10 need episodes run to 10 % remaining volume (up to 1600 scoops): "
            "`wam reproduce table5` runs the full Table V.", "",
            f"| Policy | Episodes | Remaining after {k} scoops (%) | Mean load, first {k} (m^3) | "
            "Decision ms (median) | Reached 10 % |", "| --- | --- | --- | --- | --- | --- |"]
    text += [f"| {r['name']} | {r['episodes']} | {r['remaining_pct']:.1f} | {r['mean_load_m3']:.2f} | "
             f"{_fmt(r['decision_ms_median'], '.1f')} | {r['reached']}/{r['episodes']} |" for r in progress]
    (out / "progress.md").write_text("\n".join(text) + "\n")
    (out / "paired.json").write_text(json.dumps({"pairs": pairs, "meta": meta or {}}, indent=2))
    for a, b in PAIRS:  # the headline pair keeps the plain name
        name = "paired_n10.png" if (a, b) == PAIRS[0] else f"paired_n10_{a}_vs_{b}.png"
        plot_paired_n10(results, out / name, a=a, b=b)
    plot_residual_curves(results, out / "residual_vs_scoops.png")
    return {"table": rows, "pairs": pairs}


