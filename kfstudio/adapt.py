"""A library made on another person, made this video's own: its key frames re-made at the
frames of this video that look most like them, with the joints the first pass tracked there.

Across people the matcher finds few agreeing pairs with another person's key frames, while
with a video's own key frames it tracks real footage well (docs/cross-person.md). Adapting
takes one step from the first to the second: for each stroke of the library (its key frames
from one source video, in their order) and each body half, the frames f_1 < f_2 < ... of
this video (``MIN_GAP`` apart, in the stroke's order) whose regions look most like the key
frames (``Analysis.appearance``, summed), found exactly by dynamic programming
(``ordered_frames``); each key frame is then made again from that frame, its region and the
track's joints there, under its own name.

The adapted joints are the first pass's, so they carry its errors: measured on real golfers
(benchmarks/cross_person.py --adapt), used as they are they lift some pairs and lower
others; with the joints that are off corrected (a few clicks per key frame in the studio,
where they show as unconfirmed rings) the re-run reaches what the video's own key frames
give. The studio's "Adapt the library to this video" and ``kfstudio library adapt`` make
them; checking them is the user's.
"""

from __future__ import annotations

from itertools import combinations, pairwise
from pathlib import Path

import numpy as np

from .io.video import open_video
from .model import Keyframe, Library, Track
from .track.keyframes import make_keyframe

MIN_GAP = 3  # frames between two adapted key frames of a stroke


def ordered_frames(cost: np.ndarray, gap: int = MIN_GAP) -> list[int]:
    """Frames f_0 < f_1 < ... < f_{K-1}, consecutive ones at least ``gap`` apart, that
    minimise sum_k cost[f_k, k] (cost (N, K); non-finite entries are never taken where a
    finite choice exists). Exact, O(N K): dynamic programming over (key frame, frame) with
    a running minimum of the previous row. ValueError when the video is too short."""
    cost = np.asarray(cost, float)
    n, k = cost.shape
    if k == 0:
        return []
    gap = max(int(gap), 1)
    if n < 1 + (k - 1) * gap:
        raise ValueError(f"{k} key frames {gap} frames apart need {1 + (k - 1) * gap} "
                         f"frames; the video has {n}")
    c = np.where(np.isfinite(cost), cost, 1e12)
    best = np.full((k, n), np.inf)
    back = np.zeros((k, n), np.int64)
    best[0] = c[:, 0]
    for i in range(1, k):
        prev = best[i - 1]
        run_arg = np.zeros(n, np.int64)  # argmin of prev[:f + 1]
        m = 0
        for f in range(n):
            if prev[f] < prev[m]:
                m = f
            run_arg[f] = m
        f = np.arange(gap, n)
        best[i, gap:] = prev[run_arg[f - gap]] + c[gap:, i]
        back[i, gap:] = run_arg[f - gap]
    f = int(np.argmin(best[-1]))
    out = [f]
    for i in range(k - 1, 0, -1):
        f = int(back[i, f])
        out.append(f)
    return out[::-1]


def ordered_frames_reference(cost: np.ndarray, gap: int = MIN_GAP) -> list[int]:
    """The same by trying every increasing tuple (small inputs only: the tests' check)."""
    cost = np.where(np.isfinite(cost), cost, 1e12)
    n, k = cost.shape
    best, arg = np.inf, None
    for frames in combinations(range(n), k):
        if any(b - a < gap for a, b in pairwise(frames)):
            continue
        total = float(sum(cost[f, i] for i, f in enumerate(frames)))
        if total < best - 1e-12:
            best, arg = total, list(frames)
    if arg is None:
        raise ValueError("no frames fit")
    return arg


def strokes(library: Library) -> list[list[Keyframe]]:
    """The library's key frames by stroke (one source video) and half, each in the
    stroke's order (their frames in the source); mirrored copies left out."""
    groups: dict[tuple[str, str], list[Keyframe]] = {}
    for k in library.keyframes:
        if not k.mirrored:
            groups.setdefault((Path(k.source).name, k.half), []).append(k)
    return [sorted(ks, key=lambda k: k.frame) for ks in groups.values()]


def adapt_plan(analysis, library: Library, track: Track) -> list[dict]:
    """Where each key frame goes: [{"name", "half", "frame", "joints" (J, 3), "look"}], one
    per key frame of ``library`` (mirrors left out), in the library's order."""
    if analysis.appearance is None:
        raise ValueError("adapting needs the regions' look (Analysis.appearance): analyse "
                         "with key frames that have crops")
    names = list(track.keyframe_names)
    plan = {}
    for ks in strokes(library):
        cols = [names.index(k.name) for k in ks]
        look = analysis.appearance[:, cols]
        for k, f, col in zip(ks, ordered_frames(look), cols, strict=True):
            joints = track.joints[f, :, :3].astype(np.float64)
            joints[:, 2] = (joints[:, 2] > 0).astype(float)
            plan[k.name] = {"name": k.name, "half": k.half, "frame": int(f),
                            "joints": joints, "look": float(analysis.appearance[f, col])}
    return [plan[k.name] for k in library.keyframes if k.name in plan]


def adapt_library(analysis, library: Library, track: Track) -> tuple[Library, list[dict]]:
    """The library made this video's (see the module's doc) and its plan (``adapt_plan``)."""
    plan = adapt_plan(analysis, library, track)
    made = []
    with open_video(analysis.video) as video:
        for p in plan:
            made.append(make_keyframe(video[p["frame"]], p["joints"], name=p["name"],
                                      half=p["half"], skeleton=library.skeleton,
                                      source=Path(analysis.video).name, frame=p["frame"]))
    return Library(library.skeleton, tuple(made)), plan
