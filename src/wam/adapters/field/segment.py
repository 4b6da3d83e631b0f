"""Loading events from the boom and bucket angles and the vehicle's motion.

A loading event is the work cycle around one scoop: the loader stands (a dwell: the pre-scoop
keyframes), drives forward with the boom low (approach and penetration), curls the bucket, lifts the
boom, reverses (retreat) and stands again (the post-scoop keyframes and the volume estimate). The
segmentation looks for exactly that order between two consecutive dwells; a stretch that starts
like a scoop but misses a stage is reported as skipped with the stage it lacks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wam.adapters.field.profile import SegmentationOptions

__all__ = ["LoadingEvent", "Skipped", "dwells", "find_events", "signed_speed"]


@dataclass(frozen=True)
class LoadingEvent:
    """One loading event, times in the bag's clock [s].

    Attributes:
        pre_dwell: Standing still before the scoop (pre-scoop keyframes).
        start_s: Start of the scoop's forward motion (the trajectory's first frame, end of pre_dwell).
        retreat_s: Start of the reverse motion (the trajectory's last frame).
        post_dwell: Standing still after the retreat (post-scoop keyframes, the label).
    """

    pre_dwell: tuple[float, float]
    start_s: float
    retreat_s: float
    post_dwell: tuple[float, float]


@dataclass(frozen=True)
class Skipped:
    """A stretch of the log that is not a complete loading event, and why."""

    t0_s: float
    t1_s: float
    reason: str


def signed_speed(t_s: np.ndarray, xy: np.ndarray, yaw_rad: np.ndarray, *, window_s: float) -> np.ndarray:
    """Speed along the heading [m/s], a centred difference over ``window_s`` (smooths RTK noise)."""
    half = 0.5 * window_s
    xa = np.stack([np.interp(t_s + half, t_s, xy[:, k]) for k in range(2)], axis=1)
    xb = np.stack([np.interp(t_s - half, t_s, xy[:, k]) for k in range(2)], axis=1)
    dt = np.minimum(t_s + half, t_s[-1]) - np.maximum(t_s - half, t_s[0])
    dt = np.where(dt > 0, dt, np.inf)
    v = (xa - xb) / dt[:, None]
    return v[:, 0] * np.cos(yaw_rad) + v[:, 1] * np.sin(yaw_rad)


def dwells(t_s: np.ndarray, still: np.ndarray, *, min_s: float) -> list[tuple[int, int]]:
    """Index ranges ``[i0, i1]`` (inclusive) of runs of ``still`` lasting at least ``min_s``."""
    out = []
    padded = np.concatenate([[False], still, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if t_s[b - 1] - t_s[a] >= min_s:
            out.append((int(a), int(b - 1)))
    return out


def find_events(
    t_s: np.ndarray,
    speed_mps: np.ndarray,
    boom_rad: np.ndarray,
    bucket_rad: np.ndarray,
    *,
    options: SegmentationOptions,
) -> tuple[list[LoadingEvent], list[Skipped]]:
    """Loading events on a common clock ``t_s`` (speed, boom and bucket sampled at the same times).

    Returns:
        The complete events in time order, and the stretches that looked like a scoop but were not.
    """
    o = options
    still = np.abs(speed_mps) < o.move_speed_mps
    stops = dwells(t_s, still, min_s=o.dwell_s)
    dt = np.gradient(t_s) if t_s.size > 1 else np.ones_like(t_s)
    events: list[LoadingEvent] = []
    skipped: list[Skipped] = []

    def analyse(a1: int, b0: int, b1: int):
        """('none'|'skip'|'short'|'ok', reason, retreat index) of the stretch between two dwells.

        ``b0``/``b1`` are the first/last index of the closing stop.
        """
        seg = slice(a1 + 1, b0)
        v, boom, bucket = speed_mps[seg], boom_rad[seg], bucket_rad[seg]
        fwd_low = np.flatnonzero((v > o.move_speed_mps) & (boom < o.boom_low_rad))
        # Travel, dumping, or a creep into a dwell while the boom comes down: not a scoop candidate.
        if fwd_low.size == 0 or float((v[fwd_low] * dt[seg][fwd_low]).sum()) < o.min_approach_m:
            return "none", "", -1
        i_f = int(fwd_low[0])
        # The retreat is the last run of reverse motion before the stop (a lift may back the
        # machine off a little earlier; that is not the retreat).
        rev = (v < -o.move_speed_mps) & (np.arange(v.size) > i_f)
        r0 = -1
        if rev.any():
            last = int(np.flatnonzero(rev)[-1])
            r0 = last
            while r0 > 0 and rev[r0 - 1]:
                r0 -= 1
        retreat_m = float(-(v[r0:] * dt[seg][r0:]).sum()) if r0 >= 0 else 0.0
        end = r0 if r0 >= 0 else v.size
        # Curl is the bucket turning in the world (boom + bucket angle), lip up: the relative bucket
        # angle alone falls while the boom rises through the cut. A rise above its lowest value so far.
        absolute = boom[i_f:end] + bucket[i_f:end]
        curl_gain = absolute - np.minimum.accumulate(absolute) if absolute.size else absolute
        if curl_gain.size == 0 or curl_gain.max() < o.min_curl_rad:
            # The loader often stands in the pile while it curls: the stop that closes the stretch
            # is then a pause inside the scoop, not the post-scoop dwell. Without a retreat, look
            # at the curl through the end of that stop; if it curls there, look past the stop.
            if r0 < 0:
                through = boom_rad[a1 + 1 + i_f : b1 + 1] + bucket_rad[a1 + 1 + i_f : b1 + 1]
                if (through - np.minimum.accumulate(through)).max() >= o.min_curl_rad:
                    return "short", "no curl: the bucket curls only while the loader stands", -1
            # Driving in with the boom low and no curl is repositioning, unless the loader then
            # backs out as after a scoop: only then is it a scoop that went wrong.
            if retreat_m >= o.min_retreat_m:
                got = float(np.rad2deg(curl_gain.max())) if curl_gain.size else 0.0
                return (
                    "skip",
                    (
                        f"no curl: the bucket curls {got:.0f} deg, less than "
                        f"{np.rad2deg(o.min_curl_rad):.0f} deg"
                    ),
                    -1,
                )
            # Not a scoop, but it moved like the start of one: reported, never dropped silently.
            got = float(np.rad2deg(curl_gain.max())) if curl_gain.size else 0.0
            return (
                "skip",
                (
                    f"not a scoop (repositioning?): drives in with the boom low but curls {got:.0f} deg "
                    f"(less than {np.rad2deg(o.min_curl_rad):.0f} deg) and backs off {retreat_m:.1f} m "
                    f"(less than {o.min_retreat_m:.1f} m)"
                ),
                -1,
            )
        i_c = i_f + int(np.argmax(curl_gain >= o.min_curl_rad))
        # A rise of the boom above its lowest point so far (lowering it is no lift).
        after = boom[i_c:end]
        lift_gain = after - np.minimum.accumulate(after) if after.size else after
        if lift_gain.size == 0 or lift_gain.max() < o.min_lift_rad:
            # The loader often stands while it lifts: a later stop may still complete the scoop.
            return "short", "no lift: the boom does not rise after the curl", -1
        if r0 < 0 or retreat_m < o.min_retreat_m:
            return (
                "short",
                (
                    f"no retreat: the loader backs off {retreat_m:.1f} m before it stops "
                    f"(at least {o.min_retreat_m:.1f} m)"
                ),
                -1,
            )
        return "ok", "", a1 + 1 + r0

    i = 0
    while i < len(stops) - 1:
        a0, a1 = stops[i]
        j = i + 1
        status, reason, r = analyse(a1, *stops[j])
        # A pause inside the scoop (the loader stands while it curls or lifts) is no post-scoop
        # stop: look past it, a few stops at most.
        while status == "short" and j + 1 < len(stops) and j - i < 4:
            j += 1
            status, reason, r = analyse(a1, *stops[j])
        b0, b1 = stops[j]
        if status == "none":
            i += 1
            continue
        if status == "ok":
            events.append(
                LoadingEvent(
                    pre_dwell=(float(t_s[a0]), float(t_s[a1])),
                    start_s=float(t_s[a1]),
                    retreat_s=float(t_s[r]),
                    post_dwell=(float(t_s[b0]), float(t_s[b1])),
                )
            )
        else:
            skipped.append(Skipped(float(t_s[a1]), float(t_s[b0]), reason))
        i = j
    return events, skipped
