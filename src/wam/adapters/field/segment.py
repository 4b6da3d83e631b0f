"""Loading events from the boom and bucket angles and the vehicle's motion.

A loading event is the work cycle around one scoop: the loader stands (a dwell: the pre-scoop
keyframes), drives forward with the boom low (approach and penetration), curls the bucket, lifts the
boom, reverses (retreat) and stands again (the post-scoop keyframes and the volume estimate). The
segmentation looks for exactly that order between two consecutive dwells; a stretch that starts
like a scoop but misses a stage is reported as skipped with the stage it lacks. The stretch after the
last dwell is one too: a log that ends (or is cut) inside a scoop reports that scoop as skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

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


class _Log(NamedTuple):
    """The segmentation's signals on one clock (see :func:`find_events`), with the sample spacing."""

    t_s: np.ndarray
    speed_mps: np.ndarray
    boom_rad: np.ndarray
    bucket_rad: np.ndarray
    dt_s: np.ndarray


class _Verdict(NamedTuple):
    """What the stretch between two dwells is.

    ``status``: ``"none"`` (no scoop candidate: travel, dumping), ``"skip"`` (looked like a scoop but
    is not one; ``reason`` says why), ``"short"`` (a stage is missing before this stop, but a later
    stop may complete it) or ``"ok"``; ``retreat`` is the log index where the retreat starts.
    """

    status: str
    reason: str = ""
    retreat: int = -1


def _gain(x: np.ndarray) -> np.ndarray:
    """The rise of ``x`` above its lowest value so far."""
    return x - np.minimum.accumulate(x) if x.size else x


def _last_reverse_run(v: np.ndarray, after: int, *, speed_mps: float) -> int:
    """Start of the last run of reverse motion after index ``after`` (-1: none).

    A lift may back the machine off a little earlier; that is not the retreat.
    """
    rev = (v < -speed_mps) & (np.arange(v.size) > after)
    if not rev.any():
        return -1
    r0 = int(np.flatnonzero(rev)[-1])
    while r0 > 0 and rev[r0 - 1]:
        r0 -= 1
    return r0


def _no_curl(log: _Log, o: SegmentationOptions, *, start: int, close_end: int, has_retreat: bool,
             retreat_m: float, curl_gain: np.ndarray) -> _Verdict:
    """The verdict on a stretch that drives in with the boom low but does not curl enough."""
    # The loader often stands in the pile while it curls: the stop that closes the stretch is then a
    # pause inside the scoop, not the post-scoop dwell. Without a retreat, look at the curl through
    # the end of that stop; if it curls there, look past the stop.
    if not has_retreat:
        if _gain(log.bucket_rad[start:close_end + 1]).max() >= o.min_curl_rad:
            return _Verdict("short", "no curl: the bucket curls only while the loader stands")
    got = float(np.rad2deg(curl_gain.max())) if curl_gain.size else 0.0
    # Driving in with the boom low and no curl is repositioning, unless the loader then backs out as
    # after a scoop: only then is it a scoop that went wrong.
    if retreat_m >= o.min_retreat_m:
        return _Verdict("skip", f"no curl: the bucket curls {got:.0f} deg, less than "
                                f"{np.rad2deg(o.min_curl_rad):.0f} deg")
    # Not a scoop, but it moved like the start of one: reported, never dropped silently.
    return _Verdict("skip", f"not a scoop (repositioning?): drives in with the boom low but curls "
                            f"{got:.0f} deg (less than {np.rad2deg(o.min_curl_rad):.0f} deg) and backs off "
                            f"{retreat_m:.1f} m (less than {o.min_retreat_m:.1f} m)")


def _analyse(log: _Log, o: SegmentationOptions, a1: int, b0: int, b1: int) -> _Verdict:
    """The stretch after the dwell ending at ``a1`` up to the stop ``[b0, b1]``: approach, curl,
    lift and retreat, in that order. ``b0 == len(log.t_s)`` is the end of the log (no stop)."""
    seg = slice(a1 + 1, b0)
    v, boom, bucket, dt = log.speed_mps[seg], log.boom_rad[seg], log.bucket_rad[seg], log.dt_s[seg]
    fwd_low = np.flatnonzero((v > o.move_speed_mps) & (boom < o.boom_low_rad))
    # Travel, dumping, or a creep into a dwell while the boom comes down: not a scoop candidate.
    if fwd_low.size == 0 or float((v[fwd_low] * dt[fwd_low]).sum()) < o.min_approach_m:
        return _Verdict("none")
    i_f = int(fwd_low[0])
    r0 = _last_reverse_run(v, i_f, speed_mps=o.move_speed_mps)
    retreat_m = float(-(v[r0:] * dt[r0:]).sum()) if r0 >= 0 else 0.0
    end = r0 if r0 >= 0 else v.size
    # Curl is the bucket's rotation relative to the boom, lip up, above its lowest value so far (it
    # may fall first while the operator holds the bucket level as the boom rises through the cut).
    # Boom + bucket would count a boom raised with the bucket held on the way to the truck as curl.
    curl_gain = _gain(bucket[i_f:end])
    if curl_gain.size == 0 or curl_gain.max() < o.min_curl_rad:
        return _no_curl(log, o, start=a1 + 1 + i_f, close_end=b1, has_retreat=r0 >= 0, retreat_m=retreat_m,
                        curl_gain=curl_gain)
    i_c = i_f + int(np.argmax(curl_gain >= o.min_curl_rad))
    # A rise of the boom above its lowest point so far (lowering it is no lift).
    lift_gain = _gain(boom[i_c:end])
    if lift_gain.size == 0 or lift_gain.max() < o.min_lift_rad:
        # The loader often stands while it lifts: a later stop may still complete the scoop.
        return _Verdict("short", "no lift: the boom does not rise after the curl")
    if r0 < 0 or retreat_m < o.min_retreat_m:
        until = "the log ends" if b0 == log.t_s.size else "it stops"
        return _Verdict("short", f"no retreat: the loader backs off {retreat_m:.1f} m before {until} "
                                 f"(at least {o.min_retreat_m:.1f} m)")
    return _Verdict("ok", retreat=a1 + 1 + r0)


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
        The complete events in time order, and the stretches that looked like a scoop but were not
        (one the log ends in among them: a scoop without its post-scoop stop is no event).
    """
    o = options
    stops = dwells(t_s, np.abs(speed_mps) < o.move_speed_mps, min_s=o.dwell_s)
    log = _Log(t_s, speed_mps, boom_rad, bucket_rad, np.gradient(t_s) if t_s.size > 1 else np.ones_like(t_s))
    # What closes a stretch: each stop, then the end of the log (an empty stop past the last sample),
    # so a scoop the log ends in is analysed like any other stretch and reported.
    n = t_s.size
    closers = [*stops, (n, n - 1)]
    events: list[LoadingEvent] = []
    skipped: list[Skipped] = []
    i = 0
    while i < len(stops):
        a0, a1 = stops[i]
        j = i + 1
        verdict = _analyse(log, o, a1, *closers[j])
        # A pause inside the scoop (the loader stands while it curls or lifts) is no post-scoop
        # stop: look past it, a few stops at most.
        while verdict.status == "short" and j + 1 < len(closers) and j - i < 4:
            j += 1
            verdict = _analyse(log, o, a1, *closers[j])
        b0, b1 = closers[j]
        if verdict.status == "none":
            i += 1
            continue
        if b0 == n:
            # Even a stretch with approach, curl, lift and retreat is no event when the log ends before the
            # loader stands again: the post-scoop keyframes and the label are missing.
            complete = verdict.status == "ok"
            reason = "no post-scoop stop: the log ends during the retreat" if complete else verdict.reason
            skipped.append(Skipped(float(t_s[a1]), float(t_s[-1]), reason))
        elif verdict.status == "ok":
            events.append(LoadingEvent(pre_dwell=(float(t_s[a0]), float(t_s[a1])), start_s=float(t_s[a1]),
                                       retreat_s=float(t_s[verdict.retreat]),
                                       post_dwell=(float(t_s[b0]), float(t_s[b1]))))
        else:
            skipped.append(Skipped(float(t_s[a1]), float(t_s[b0]), verdict.reason))
        i = j
    return events, skipped
