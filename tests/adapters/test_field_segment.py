"""Loading-event segmentation on synthetic streams: scoops with pauses, and rejected motion reported."""

from __future__ import annotations

import numpy as np

from wam.adapters.field.profile import load_profile
from wam.adapters.field.segment import find_events

DT_S = 0.05


def stream(phases):
    """Concatenate phases ``(duration_s, speed_mps, boom_deg_end, absolute_bucket_deg_end)``.

    Boom and absolute bucket angle (boom + bucket) ramp linearly to their end values over each phase;
    returns t, speed, boom, bucket (relative) on one clock.
    """
    t, v, boom, absolute = [], [], [], []
    b0, a0, t0 = 30.0, 10.0, 0.0
    for dur, speed, b1, a1 in phases:
        n = round(dur / DT_S)
        f = np.arange(1, n + 1) / n
        t.append(t0 + DT_S * np.arange(1, n + 1))
        v.append(np.full(n, speed))
        boom.append(b0 + (b1 - b0) * f)
        absolute.append(a0 + (a1 - a0) * f)
        b0, a0, t0 = b1, a1, t0 + dur
    boom_rad = np.deg2rad(np.concatenate(boom))
    abs_rad = np.deg2rad(np.concatenate(absolute))
    return np.concatenate(t), np.concatenate(v), boom_rad, abs_rad - boom_rad


DWELL = (1.5, 0.0)
# Lower the boom while standing, drive in with the boom rising through the cut, stop and curl in the
# pile (the pause that hid 106 of 1,000 simulated events), lift standing, then retreat and stand.
SCOOP_PAUSED_CURL = [
    (*DWELL, 30.0, 10.0),
    (1.5, -0.5, -37.0, 0.0),
    (*DWELL, -37.0, 0.0),
    (3.0, 1.5, -37.0, 0.0),
    (3.0, 0.8, 3.0, 0.0),
    (1.5, 0.0, 4.0, 49.0),
    (1.0, -0.3, 18.0, 49.0),
    (1.5, 0.0, 32.0, 49.0),
    (3.0, -1.5, -30.0, -13.0),
    (*DWELL, -30.0, -13.0),
]


def test_scoop_that_curls_while_standing_is_found():
    o = load_profile(None).segmentation
    t, v, boom, bucket = stream(SCOOP_PAUSED_CURL)
    events, skipped = find_events(t, v, boom, bucket, options=o)
    assert skipped == []
    assert len(events) == 1
    ev = events[0]
    # Sums of the phases: the scoop starts as the dwell before the drive-in ends (4.5 s),
    # and retreats at 14.5 s.
    assert abs(ev.start_s - 4.5) < 0.1
    assert abs(ev.retreat_s - 14.5) < 0.1
    assert ev.post_dwell[0] > ev.retreat_s


def test_repositioning_is_reported_and_a_creep_is_not():
    o = load_profile(None).segmentation
    phases = [
        (*DWELL, 30.0, 10.0),
        # A creep into the dwell while the boom comes down: 0.2 m, less than min_approach_m.
        (1.0, 0.2, -37.0, 0.0),
        (*DWELL, -37.0, 0.0),
        # A drive-in with the boom low, but no curl and no retreat: repositioning, not a scoop.
        (2.0, 1.5, -37.0, 0.0),
        (*DWELL, -37.0, 0.0),
    ]
    t, v, boom, bucket = stream(phases)
    events, skipped = find_events(t, v, boom, bucket, options=o)
    assert events == []
    assert len(skipped) == 1
    s = skipped[0]
    # From the end of the second dwell (4.0 s) to the start of the last (6.0 s).
    assert abs(s.t0_s - 4.0) < 0.1 and abs(s.t1_s - 6.0) < 0.1
    assert "not a scoop" in s.reason and "curls 0 deg" in s.reason


def test_boom_raised_while_driving_with_the_bucket_held_is_no_curl():
    """Driving to the truck raising the boom with the bucket held low, then backing off: boom + bucket
    rises by the boom's 50 deg, but the bucket does not turn relative to the boom: no loading event."""
    o = load_profile(None).segmentation
    phases = [
        (*DWELL, -37.0, -27.0),
        # Drive forward with the boom low, raising it 50 deg; the bucket keeps its angle to the boom
        # (absolute angle = boom + 10 deg throughout).
        (1.0, 1.5, -37.0, -27.0),
        (3.0, 1.5, 13.0, 23.0),
        (1.5, 0.0, 25.0, 35.0),
        (3.0, -1.5, 25.0, 35.0),
        (*DWELL, 25.0, 35.0),
    ]
    t, v, boom, bucket = stream(phases)
    events, _ = find_events(t, v, boom, bucket, options=o)
    assert events == []


def test_a_scoop_the_log_ends_in_is_reported():
    """A log that ends (a recorder stopped or a bag cut) before the post-scoop stop: whatever stage the
    scoop is in, the stretch after the last dwell is reported as skipped, never dropped."""
    o = load_profile(None).segmentation
    # Cut in the retreat: approach, curl, lift and the start of the reverse motion, no stop after.
    t, v, boom, bucket = stream(SCOOP_PAUSED_CURL[:-1])
    events, skipped = find_events(t, v, boom, bucket, options=o)
    assert events == []
    (s,) = skipped
    assert abs(s.t0_s - 4.5) < 0.1 and s.t1_s == t[-1]
    assert "no post-scoop stop" in s.reason and "log ends" in s.reason
    # Cut anywhere from the drive-in on: one stretch, from the pre-scoop dwell to the log's end.
    for k in range(4, len(SCOOP_PAUSED_CURL)):
        t, v, boom, bucket = stream(SCOOP_PAUSED_CURL[:k])
        events, skipped = find_events(t, v, boom, bucket, options=o)
        assert events == [], k
        assert [(round(s.t0_s, 1), s.t1_s) for s in skipped] == [(4.5, t[-1])], k
        assert skipped[0].reason, k
    # The same log with its retreat and a stop: one event, nothing skipped (the tail after it is empty).
    t, v, boom, bucket = stream(SCOOP_PAUSED_CURL)
    assert find_events(t, v, boom, bucket, options=o)[1] == []
