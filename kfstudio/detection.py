"""Finding strokes in an analysed video: minima of the key frames' distance curves (the
paper's recognition, section 4), gated by the fit and the look; the distance matrix."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .io.video import open_video
from .model import Library
from .track.fit import FIT_PAIRS, keyframe_pairs
from .track.keyframes import half_joints
from .track.kinematics import motion_events, progress
from .track.pipeline import PipelineOptions, score_table
from .track.recognise import (
    PROMINENCE,
    SEARCH_SLACK,
    SLACK,
    STROKE_PROMINENCE,
    Z_MAX_SEARCH,
    detect_strokes,
    find_minima,
    finite_curve,
    stroke_length,
    stroke_score,
)

if TYPE_CHECKING:
    from .analysis import Analysis
    from .model import Track


def stroke_keyframes(library: Library, name: str) -> tuple[list[int], list[int]]:
    """Library indices and frame offsets of the stroke that key frame ``name`` starts: the
    key frames of its body half taken from the same source, in library order, mirrored
    when ``name`` is (a mirrored stroke is its key frames' mirror images)."""
    first = library.get(name)
    idx = [i for i, k in enumerate(library.keyframes)
           if k.half == first.half and k.source == first.source
           and k.mirrored == first.mirrored and k.frame >= first.frame]
    return idx, [library.keyframes[i].frame - first.frame for i in idx]


def _evidence(score: np.ndarray) -> float:
    """How well a stroke fits the video at its best frames (lower is better): the mean of
    the lowest 1% of its aligned score (at least 3 frames)."""
    c = np.sort(finite_curve(score))
    return float(c[: max(3, len(c) // 100)].mean())


LOOK_MARGIN = 0.04  # appearance distance a stroke's start may be behind the nearest phase


def _looks_like(analysis: Analysis, library: Library, col: int, frame: int) -> bool:
    """Whether the frame's region looks like key frame ``col`` at least nearly as much as
    like any other key frame of its half (within LOOK_MARGIN of the nearest;
    ``track.appearance``; True where the look was not measured).

    A stroke's start detected where the frame looks like another phase is a minimum of a
    flat stretch: on the real golf swings with own key frames, golfer 1's address frames
    gave five "tops" besides the labelled one (their key frames agree with the frames
    everywhere; the top key frame is 0.06-0.11 farther than the nearest there: all left
    out), golfer 3's two (0.09: left out; 0.007: kept). The margin keeps a start whose frame
    is between two close phases (a render's forehand start 3 frames late: 0.015 nearer the
    contact key frame). A key frame without a crop (no look) is not gated."""
    look = analysis.appearance
    if look is None:
        return True
    half = library.keyframes[col].half
    idx = [i for i, k in enumerate(library.keyframes) if k.half == half]
    row = np.asarray(look[frame], np.float64)[idx]
    if not np.isfinite(row).any():
        return True
    row = np.where(np.isfinite(row), row, np.inf)
    own = row[idx.index(col)]
    return bool(not np.isfinite(own) or own <= row.min() + LOOK_MARGIN)


def detect(analysis: Analysis, library: Library, keyframe: str | None = None, *,
           score: str = "own", single: bool = False,
           speeds: tuple[float, float] | None = None,
           prominence: float | None = None) -> dict:
    """Detections of the start of the stroke that ``keyframe`` (default: the first) begins.

    With ``single`` the paper's rule: minima of that key frame's own curve; otherwise the
    stroke's key frames together (``detect_strokes``), each detection with its score (the
    key frames' mean normalised distance, lower is better) and speed; ``speeds`` (slowest,
    fastest, e.g. (0.3, 3.0)) searches the stroke's speed in that range, with the curves in
    robust z units and a fixed threshold. When the library holds the stroke's
    mirror images too (``--mirror``), the stroke or its mirror is chosen per video by the
    better fit (``mirrored`` in the result); naming a mirrored key frame uses it alone.
    ``score`` "own" uses the matcher's own cost, "residual" the translation residual,
    "combined" both. ``prominence`` (x the score's spread; default 0.6, the single rule's
    PROMINENCE) is how far a minimum must stand out: 1.5 was better for strokes among long
    rest (the tennis tuning renders), and much worse for back-to-back cycles (Weizmann).
    """
    names = library.names()
    name = keyframe or next((k.name for k in library.keyframes if not k.mirrored), names[0])
    library.get(name)  # a clear error for an unknown name
    table = score_table(analysis.results, score)
    candidates = [name]
    if not library.get(name).mirrored and f"{name}_mirrored" in names:
        candidates.append(f"{name}_mirrored")
    if prominence is not None and not prominence > 0:
        raise ValueError(f"prominence must be > 0, got {prominence}")
    stand_out = {} if prominence is None else {"prominence": prominence}
    opts = dict(stand_out)
    if speeds is not None:
        lo, hi = speeds
        if not 0 < lo <= hi:
            raise ValueError(f"speeds must be 0 < slowest <= fastest, got {speeds}")
        opts.update({"scales": tuple(np.geomspace(1 / hi, 1 / lo, 25)), "slack": SEARCH_SLACK,
                     "normalise": "z", "z_max": Z_MAX_SEARCH})
    best = None
    for cand in candidates:
        idx, offsets = stroke_keyframes(library, cand)
        col = names.index(cand)
        if single or len(idx) < 2:
            curve = table[:, col]
            frames = find_minima(curve, min_separation=stroke_length(
                [library.keyframes[i].frame for i in idx]), **stand_out)
            found = [{"frame": int(f)} for f in frames]
        else:
            strokes = detect_strokes(table[:, idx], offsets, **opts)
            curve = stroke_score(table[:, idx], offsets, opts.get("scales", (1.0,)),
                                 opts.get("slack", SLACK), opts.get("normalise", "median"))[0]
            found = [{"frame": int(f), "score": round(float(z), 3), "speed": round(float(v), 3)}
                     for f, z, v in zip(strokes.frames, strokes.score, strokes.speed,
                                        strict=True)]
        fit = _evidence(curve)
        if best is None or fit < best[0]:
            rule = prominence or (PROMINENCE if single or len(idx) < 2 else STROKE_PROMINENCE)
            best = (fit, cand, col, found, curve, rule)
    _, chosen, col, found, curve, rule = best
    for d in found:
        d.update({"keyframe": chosen, "distance": float(analysis.results.distances[d["frame"],
                                                                                  col])})
    # where the stroke's key frames do not agree with the frames, a minimum is noise: a
    # detection stands only where one of them has FIT_PAIRS agreeing pairs (track.fit)
    idx, offsets = stroke_keyframes(library, chosen)
    pairs = [keyframe_pairs(analysis.results.own_costs, analysis.results.n_edges, library, i)
             for i in idx]
    n = len(analysis.results.own_costs)
    for d in found:
        speed = d.get("speed", 1.0) or 1.0
        at = [p[int(np.clip(d["frame"] + round(o / speed), 0, n - 1))]
              for p, o in zip(pairs, offsets, strict=True)]
        d["fit"] = round(float(min(max(at, default=0.0) / FIT_PAIRS, 1.0)), 3)
        d["looks_like"] = _looks_like(analysis, library, col, d["frame"])
    # the pairs gate only where the own cost counts agreeing pairs (order structure): the
    # chamfer matcher's never does, and it lost every detection to it
    gate = analysis.matcher == "order"

    def stands(d: dict) -> bool:
        return (d["fit"] >= 1.0 or not gate) and d["looks_like"]

    rejected = [d for d in found if not stands(d)]
    found = [d for d in found if stands(d)]
    curves = _curves(table, names)
    # the curve the rule read and how deep a minimum of it must be to count (the studio's
    # timeline draws both)
    # (over its median, as the timeline plots curves: 1 is as close as usual)
    c = finite_curve(curve)
    med = float(np.median(c)) if len(c) else 0.0
    c = c / med if med > 0 else c
    depth = rule * float(np.percentile(c, 90) - np.percentile(c, 10)) if len(c) else 0.0
    return {"keyframe": chosen, "score": score, "mirrored": chosen != name,
            "span": int(max(offsets, default=0)), "detections": found,
            "rejected": rejected, "curves": curves,
            "stroke_score": [round(float(v), 4) for v in c], "depth": round(depth, 4)}


def _curves(table: np.ndarray, names: list[str]) -> dict[str, list]:
    """Each key frame's distance curve as JSON lists (None where nothing matched)."""
    return {n: [None if not np.isfinite(v) else round(float(v), 4) for v in table[:, i]]
            for i, n in enumerate(names)}


UNFIT = "the library does not fit this video: its skeleton is a guess"


def detect_by_motion(analysis: Analysis, library: Library, track: Track,
                     keyframe: str | None = None, *, at: str = "onset",
                     anyway: bool = False) -> dict:
    """Detections of the stroke that ``keyframe`` (default: the first) begins, read off the
    tracked joints (``track.kinematics``): each movement of the skeleton from that key
    frame's pose towards the stroke's next key frame's, reported at its onset (``at``
    "onset": a phase that starts from rest, such as the top of a backswing), at its
    fastest frame ("peak": a tennis contact) or at its end ("end": where the pose reaches
    the next key frame's, such as a golf impact). For a library made on another person,
    whose key frames' edge points do not recur in this video (``detect`` then keeps
    nothing); the result has ``detect``'s shape (``curves``: the key frames' own-cost
    curves, as ``detect`` gives them), with ``progress`` the curve it read.

    Where the track says the library does not fit the video (``track.fit``'s verdict in
    ``track.meta``), the movements of its skeleton, a guess, are no detections: all are
    listed under ``rejected`` with the reason ``UNFIT``, unless ``anyway`` (the tennis
    sample tracked with a golfer's library gave five "tops" otherwise, its swings with the
    tennis library one or two "forehands" each; docs/cross-person.md)."""
    names = library.names()
    name = keyframe or next((k.name for k in library.keyframes if not k.mirrored), names[0])
    first = library.get(name)
    idx, offsets = stroke_keyframes(library, name)
    if len(idx) < 2:
        raise ValueError(f"key frame {name} starts a stroke of one key frame: the motion "
                         "towards the stroke's next key frame (its half's, from the same "
                         "video, later) is what --by motion reads")
    second = library.keyframes[idx[1]]
    if track.n_frames != len(analysis.boxes):
        raise ValueError(f"the track has {track.n_frames} frames, the video "
                         f"{len(analysis.boxes)}")
    ids = [j for j in half_joints(library.skeleton, first.half)
           if first.joints[j, 2] > 0 and second.joints[j, 2] > 0]
    # a frame where some joint used has no estimate (not finite, or left at the image's
    # corner, as a track without joints there holds it; a joint a key frame marks hidden
    # still has its estimate, and counts)
    xy = track.joints[:, ids, :2]
    seen = (np.isfinite(xy).all(axis=2) & (xy != 0).any(axis=2)).all(axis=1)
    s = progress(track.joints, analysis.boxes[:, 3] - analysis.boxes[:, 1], first, second,
                 ids, seen)
    found, left = motion_events(s, at)
    for d in found + left:
        d["keyframe"] = name
    fits = track.meta.get("fit", {}).get("verdict") != "does not fit"
    if not fits and not anyway:
        for d in found:
            d["reason"] = UNFIT
        found, left = [], sorted(found + left, key=lambda d: d["frame"])
    return {"keyframe": name, "next": second.name, "by": "motion", "at": at, "fits": fits,
            "mirrored": bool(first.mirrored), "span": int(offsets[1]), "detections": found,
            "rejected": left, "progress": [round(float(v), 4) for v in s],
            "curves": _curves(score_table(analysis.results, "own"), names)}


def merge_events(per_library: dict[str, dict]) -> list[dict]:
    """One labelled event list from several libraries' ``detect`` results: every detection
    labelled by its stroke's first key frame; where two strokes of different labels fire
    within half a stroke of each other, only the one with the better (lower) score is kept
    (a frame shows one stroke)."""
    cands = []
    for path, out in per_library.items():
        label = out["keyframe"].removesuffix("_mirrored")
        gap = max(3, int(out.get("span", 10)) // 2)
        for d in out["detections"]:
            cands.append({"frame": d["frame"], "label": label, "library": path,
                          "speed": d.get("speed"),
                          "score": d.get("score"), "_gap": gap})
    order = sorted(cands, key=lambda e: e["score"] if e["score"] is not None else 0.0)
    kept: list[dict] = []
    for e in order:
        if all(abs(e["frame"] - k["frame"]) > max(e["_gap"], k["_gap"]) or
               e["label"] == k["label"] for k in kept):
            kept.append(e)
    return [{k: v for k, v in e.items() if k != "_gap"}
            for e in sorted(kept, key=lambda e: e["frame"])]


def distance_matrix(video_path, analysis: Analysis, library: Library, frames: range, *,
                    against: str = "self", half: str = "upper",
                    options: PipelineOptions | None = None, score: str = "residual") -> np.ndarray:
    """The paper's distance matrix (figures 4-6) over a frame range.

    ``against="keyframes"``: (F, K) rows of the key frames' curves; ``"self"``: (F, F), every
    frame of the range matched to every other as if it were a key frame (its edges in the
    same region and with the key frames' sampling step). Row = reference, column = frame.
    """
    frames = list(frames)
    if against == "keyframes":
        return score_table(analysis.results, score)[frames]
    if against != "self":
        raise ValueError(f"against must be 'self' or 'keyframes', got {against!r}")
    from .track.pipeline import PreparedLibrary, frame_edges

    prep = PreparedLibrary(library, options or PipelineOptions())
    if half not in prep.steps:
        raise ValueError(f"the library has no {half} key frames to take the sampling step from")
    step = prep.steps[half]
    with open_video(video_path) as video:
        edges = [frame_edges(video[t], analysis.boxes[t], half, step) for t in frames]
    matcher = prep.matcher
    prepared = matcher.prepare_many(edges)
    out = np.full((len(frames), len(frames)), np.inf)
    for j, e in enumerate(edges):
        for i, m in enumerate(matcher.match_many(prepared, e)):
            out[i, j] = m.distance if score == "residual" else m.own_cost
    return out
