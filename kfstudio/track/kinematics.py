"""A stroke found in the tracked joints' motion instead of the distance curves: where the
skeleton starts moving (or moves fastest) from one key frame's pose towards the stroke's
next key frame's.

The distance curves' minima find a stroke where a key frame's edge points recur in the
frame, and across people they do not (docs/cross-person.md, "The top of the backswing":
F1 0 on every golfer tracked with another golfer's library), while the track carries (upper
PCK@0.2 0.89-0.99 there). So the stroke is read off the track: each frame's progress from
key frame A's pose towards key frame B's,

    s(t) = (x(t) - a) . (b - a) / |b - a|^2,

with x(t) the frame's joints over the video's median region height and a, b the key frames'
joints over their own region heights (so people of other sizes compare), summed over the
joints both key frames show; the joints are not centred, so only the changes of s count
(the body's own travel, e.g. a golfer's sway, counts with the limbs). A movement is a
maximal run of frames where s rises (its 3-frame mean step is > 0); its peak is its
fastest step, its onset the first frame of the climb to that peak (walking back from the
peak while the step stays >= ONSET_SHARE of it).
A movement counts where it covers at least MIN_PROGRESS of the way from A to B and at least
RELATIVE of the video's largest movement: the rest (a hand's jitter at address, a waggle)
are left out and listed.

``at="onset"`` reports the onset: the start of a phase that begins from rest, such as the
top of a golf backswing (the downswing's start after a still top). ``at="peak"`` reports
the fastest frame: an event in the middle of a motion, such as a tennis contact.
``at="end"`` reports the run's last frame, where the pose stops moving towards B's (it
has reached B's or turns away): an event the motion arrives at, such as a golf impact
reached at the end of the downswing, with B's key frame at the impact.
"""

from __future__ import annotations

import numpy as np

from ..model import Keyframe

AT = ("onset", "peak", "end")
# Set on the three labelled golf swings' reference joints (the pose estimator's, not the
# tracks): the onset lands within 4 frames of the labelled top of the backswing on all nine
# library/golfer pairs at 0.05 and at 0.1. Between the two the tracks chose (the twelve
# labelled golf pairs, nine single and three merged, so not held out): 0.05 finds 4 of the 6
# foreign pairs' tops against 3 and leaves out golfer 2's own false top at 135
# (docs/cross-person.md)
ONSET_SHARE = 0.05
# of the way from key frame A's pose to B's: 0.1 left out the true top of golfer 1 tracked
# with golfers 2 and 3's merged library (0.077; the blended exemplars move less towards one
# of them), and 0.05 changes nothing else measured (docs/cross-person.md)
MIN_PROGRESS = 0.05
RELATIVE = 0.5  # x the video's largest movement


def progress(joints: np.ndarray, heights: np.ndarray, first: Keyframe, second: Keyframe,
             ids, seen: np.ndarray | None = None) -> np.ndarray:
    """(n,) each frame's progress from ``first``'s pose towards ``second``'s, in units of
    the way between them (0 at A's pose and 1 at B's where the person stands where the key
    frames' did; elsewhere an offset, which nothing here reads: only its changes count);
    ``joints`` (n, J, >=2) px, ``heights`` (n,) the frames' region heights (their median
    scales the video), ``ids`` the joints used; ``seen`` (n,) bool, the frames whose
    joints were estimated (None: all): the others' progress is interpolated from the
    nearest estimated frames, so that a frame without joints is no movement."""
    ids = list(ids)
    if not ids:
        raise ValueError(f"key frames {first.name} and {second.name} show no joint in common")
    heights = np.asarray(heights, np.float64)
    heights = heights[np.isfinite(heights) & (heights > 0)]
    if len(heights) == 0:
        raise ValueError("the video has no region to scale its joints by")
    # a key frame's box is never empty (Keyframe checks it)
    a = first.joints[ids, :2] / float(first.box[3] - first.box[1])
    b = second.joints[ids, :2] / float(second.box[3] - second.box[1])
    d = (b - a).ravel()
    if not d @ d > 0:
        raise ValueError(f"key frames {first.name} and {second.name} have the same pose: "
                         "no motion leads from one to the other")
    x = np.asarray(joints, np.float64)[:, ids, :2] / float(np.median(heights))
    s = ((x - a[None]).reshape(len(x), -1) @ d) / float(d @ d)
    if seen is None:
        return s
    seen = np.asarray(seen, bool)
    if not seen.any():
        raise ValueError("no frame of the track has joints")
    t = np.arange(len(s))
    return np.interp(t, t[seen], s[seen])


def steps(s: np.ndarray) -> np.ndarray:
    """The progress's step per frame, a 3-frame mean of its central difference."""
    s = np.asarray(s, np.float64)
    if len(s) < 2:
        return np.zeros(len(s))
    return np.convolve(np.gradient(s), np.ones(3) / 3, mode="same")


def movements(s: np.ndarray, onset_share: float = ONSET_SHARE) -> list[dict]:
    """Every maximal run of rising progress: its first and last frame, peak (fastest step),
    onset and the progress it covers from the onset to the run's end."""
    v = steps(s)
    out, t, n = [], 0, len(v)
    while t < n:
        if not v[t] > 0:
            t += 1
            continue
        first = t
        while t < n and v[t] > 0:
            t += 1
        last = t - 1
        peak = first + int(np.argmax(v[first:last + 1]))
        onset = peak
        while onset > first and v[onset - 1] >= onset_share * v[peak]:
            onset -= 1
        out.append({"onset": onset, "peak": peak, "first": first, "last": last,
                    "progress": float(s[last] - s[onset])})
    return out


def motion_events(s: np.ndarray, at: str = "onset", *, onset_share: float = ONSET_SHARE,
                  min_progress: float = MIN_PROGRESS,
                  relative: float = RELATIVE) -> tuple[list[dict], list[dict]]:
    """(kept, left out): the movements of progress curve ``s`` as events, each with its
    ``frame`` (the onset, the peak or the end, by ``at``), ``onset``, ``peak``, ``end`` and
    ``progress``."""
    if at not in AT:
        raise ValueError(f"at must be one of {AT}, got {at!r}")
    runs = movements(s, onset_share)
    best = max((r["progress"] for r in runs), default=0.0)
    kept, left = [], []
    for r in runs:
        event = {"frame": int(r["last" if at == "end" else at]), "onset": int(r["onset"]),
                 "peak": int(r["peak"]), "end": int(r["last"]),
                 "progress": round(r["progress"], 3)}
        ok = r["progress"] >= min_progress and r["progress"] >= relative * best
        (kept if ok else left).append(event)
    return kept, left
