"""Scoops from the tool's motion: standing spells separate them, the lip and pitch label the phases.

Between two standing spells (``dwell_s`` or longer, the pile settling with the bucket still) the tool
makes one scoop: the longest stretch of continuous motion (moves of more than ``max_step_m`` between
two frames are relocations, not motion). The last frame of the spell before is the pre-scoop frame,
the last frame of the spell after the post-scoop frame. Within the stretch: *approach* until the lip
first goes ``cut_depth_m`` under the pre-scoop surface, *cut* until the bucket curls (nose up faster
than ``curl_rate``; of several such spells, the one that turns it most), *curl* while it does, *lift*
after; the stretch ends the scoop, and its last frame is where the load is counted. A stretch missing
a stage is skipped with the stage it lacks.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wam.adapters.field.segment import dwells
from wam.geometry.trajectory import PHASE_APPROACH, PHASE_CURL, PHASE_CUT, PHASE_LIFT

from .profile import ChronoProfile

__all__ = ["ToolEvent", "find_tool_events", "label_phases"]


@dataclass(frozen=True)
class ToolEvent:
    """One scoop's frame indices: ``pre`` and ``post`` settled frames, the moving stretch ``[start, end]``."""

    pre: int
    start: int
    end: int
    post: int


def find_tool_events(t_s: np.ndarray, lip_xyz: np.ndarray, pitch_rad: np.ndarray,
                     profile: ChronoProfile) -> tuple[list[ToolEvent], list[tuple[int, int, str]]]:
    """Scoops of a run, and the moving stretches that are none: ``(first frame, last frame, reason)``."""
    n = len(t_s)
    if n < 2:
        return [], [(0, max(n - 1, 0), "the run has fewer than two frames")]
    dt = np.diff(t_s)
    step = np.linalg.norm(np.diff(lip_xyz, axis=0), axis=1)
    turn = np.abs(np.diff(pitch_rad))
    jump = step > profile.max_step_m
    # A curl turns the bucket while its lip moves little: a tenth of the curl rate is motion too.
    moving = ~jump & ((step > profile.still_speed_mps * dt) | (turn > 0.1 * profile.curl_rate_radps * dt))
    # A frame stands when neither of its moves is tool motion (a relocation counts as standing: it
    # is the bucket being put somewhere, not a scoop).
    still = np.ones(n, dtype=bool)
    still[:-1] &= ~moving
    still[1:] &= ~moving
    spells = dwells(t_s, still, min_s=profile.dwell_s)
    events, skipped = [], []
    if spells and spells[0][0] > 0 and moving[: spells[0][0]].any():
        skipped.append((0, spells[0][0], "no standing spell before the first motion (no pre-scoop frame)"))
    for (_, b0), (a1, b1) in itertools.pairwise(spells):
        seg = moving[b0:a1]  # moves b0 -> b0 + 1 ... a1 - 1 -> a1
        if not seg.any():
            continue  # a relocation between two spells
        # Longest run of consecutive moving segments.
        padded = np.concatenate([[False], seg, [False]])
        edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
        runs = list(zip(edges[::2], edges[1::2], strict=True))
        s0, s1 = max(runs, key=lambda r: r[1] - r[0])
        events.append(ToolEvent(pre=b0, start=b0 + int(s0), end=b0 + int(s1), post=b1))
    last = spells[-1][1] if spells else 0
    if moving[last:].any():
        skipped.append((last, n - 1, "the run ends before the pile stands settled after the motion"))
    if not spells:
        skipped = [(0, n - 1, f"no standing spell of {profile.dwell_s:g} s in the run")]
    return events, skipped


def label_phases(lip_xyz: np.ndarray, pitch_rad: np.ndarray, t_s: np.ndarray,
                 surface_at: Callable[[np.ndarray], np.ndarray],
                 profile: ChronoProfile) -> tuple[np.ndarray | None, str]:
    """Phase per frame of a moving stretch, or None and the reason it is no scoop."""
    depth = surface_at(lip_xyz[:, :2]) - lip_xyz[:, 2]
    cutting = np.flatnonzero(depth > profile.cut_depth_m)
    if not cutting.size:
        return None, (f"no cut: the lip never goes {profile.cut_depth_m:g} m under the pre-scoop surface "
                      f"(deepest {np.nanmax(depth):.2f} m)")
    c0 = int(cutting[0])
    rate = np.gradient(pitch_rad, t_s) if len(t_s) > 1 else np.zeros_like(t_s)
    curling = np.flatnonzero(-rate[c0:] > profile.curl_rate_radps) + c0
    if not curling.size:
        return None, "no curl: the bucket never tilts nose up after the cut"
    # A curl lasts while the nose-up rate holds (one slow frame inside it does not end it). The
    # bucket may also tilt a little during the cut (an attack-angle correction, a wobble): the curl
    # is the spell that turns it most, and what comes before it is cut.
    spells = np.split(curling, np.flatnonzero(np.diff(curling) > 2) + 1)
    k0, k1 = max(((int(sp[0]), int(sp[-1])) for sp in spells),
                 key=lambda k: pitch_rad[k[0]] - pitch_rad[k[1]])
    curl = pitch_rad[k0] - pitch_rad[k1]
    if curl < profile.min_curl_rad:
        return None, f"no curl: the bucket tilts {np.degrees(curl):.1f} deg, less than the profile's minimum"
    vz = np.gradient(lip_xyz[:, 2], t_s)
    if not np.any(vz[k1 + 1:] > profile.lift_speed_mps):
        return None, "no lift: the lip does not rise after the curl"
    phase = np.full(len(t_s), PHASE_LIFT, dtype=np.uint8)
    phase[:c0] = PHASE_APPROACH
    phase[c0:k0] = PHASE_CUT
    phase[k0:k1 + 1] = PHASE_CURL
    return phase, ""
