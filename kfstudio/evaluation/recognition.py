"""Stroke-start detection on rendered tennis: precision, recall and F1 (+/- 3 frames).

Each matcher's analysis of a case gives the key frames' curves; detections are made the
way ``kfstudio detect`` makes them (the stroke's key frames aligned, the matcher's own
cost), and for the order-structure matcher also by the paper's rule (minima of the first
key frame's curve alone). A stroke whose frames gave the key frames is not scored (finding
it is trivial).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..analysis import Analysis, own_keyframes
from ..detection import detect, merge_events, stroke_keyframes
from ..model import Library
from ..track.keyframes import half_joints
from ..track.recognise import detect_strokes, score_detections
from .cases import Case
from .tracking import timed_analysis

TOLERANCE = 3  # frames
MATCHERS = ("order", "shape-context", "chamfer")
ORACLE = "oracle: true pose aligned"  # not a method: what the rule reaches on exact joints
# the case's library with the other strokes' libraries (cases.stroke_libraries), their
# detections merged into one labelled list (``kfstudio detect --library A --library B``)
SEVERAL = "order aligned, with backhand + serve libraries"


def timed_analyses(case: Case, cache: str, workers: int,
                   done: dict[str, tuple[Analysis, float]] | None = None,
                   matchers: tuple[str, ...] = MATCHERS) -> dict:
    """(Analysis, seconds) per matcher (default options: pruned); ``done`` are reused."""
    out = dict(done or {})
    for matcher in matchers:
        if matcher not in out:
            out[matcher] = timed_analysis(case, cache, workers, matcher)
    return out


def scored(found, events, excluded, tolerance: int = TOLERANCE) -> dict:
    """score_detections after dropping ``excluded`` true events and detections near them."""
    keep = [e for e in events if all(abs(e - x) > tolerance for x in excluded)]
    found = [f for f in found if all(abs(f - x) > tolerance for x in excluded)]
    s = score_detections(found, keep, tolerance)
    s["detections"] = [int(f) for f in found]
    return s


def key_stroke_starts(case: Case, label: str) -> list[int]:
    """True starts of the strokes the case's key frames were taken from."""
    own = list(own_keyframes(case.library, case.video))
    if not own:
        return []
    before = [int(e) for e in case.truth.event_frames(label) if e <= min(own) + TOLERANCE]
    return [max(before)] if before else []


def stroke_analyses(case: Case, libraries: dict[str, Library], cache: str,
                    workers: int) -> dict[str, tuple[Library, Analysis, float]]:
    """(library, Analysis, seconds) of the case with each other stroke's library (order
    structure, default options)."""
    out = {}
    for stroke, library in libraries.items():
        analysis, seconds = timed_analysis(replace(case, library=library), cache, workers,
                                           "order")
        out[stroke] = (library, analysis, seconds)
    return out


def several_libraries_row(case: Case, analysis: Analysis, seconds: float, others: dict,
                          label: str, events, excluded) -> dict:
    """The case's stroke detected beside the other strokes' (``stroke_analyses``), one
    labelled event list (``merge_events``): its figures, and each other stroke's F1 where
    the case has such events."""
    per = {"own": detect(analysis, case.library, score="own")}
    for stroke, (library, a, _) in others.items():
        per[stroke] = detect(a, library, score="own")
    merged = merge_events(per)
    found = [e["frame"] for e in merged if e["library"] == "own"]
    row = scored(found, events, excluded)
    total = seconds + sum(s for _, _, s in others.values())
    row["ms_per_frame"] = 1000.0 * total / case.truth.n_frames
    row["on_other_events"] = on_other_events(found, case, label)
    row["other_strokes"] = {}
    for stroke in others:
        truth = [int(e) for e in case.truth.event_frames(f"{stroke}_start")]
        if truth:
            row["other_strokes"][stroke] = scored(
                [e["frame"] for e in merged if e["library"] == stroke], truth, [])
    return row


def detection_figures(case: Case, analyses: dict, label: str = "forehand_start",
                      others: dict | None = None) -> dict:
    """Figures per method on one case; ``analyses`` from ``timed_analyses``, ``others``
    (optional) from ``stroke_analyses``."""
    events = [int(e) for e in case.truth.event_frames(label)]
    excluded = key_stroke_starts(case, label)
    n = case.truth.n_frames
    rows = {}
    for matcher, (analysis, seconds) in analyses.items():
        ways = [("aligned", False)] + ([("single", True)] if matcher == "order" else [])
        for way, single in ways:
            found = [d["frame"] for d in detect(analysis, case.library, score="own",
                                                single=single)["detections"]]
            row = scored(found, events, excluded)
            row["ms_per_frame"] = 1000.0 * seconds / n
            row["on_other_events"] = on_other_events(found, case, label)
            rows[f"{matcher} {way}"] = row
    if others:
        rows[SEVERAL] = several_libraries_row(case, *analyses["order"], others, label, events,
                                              excluded)
    found = pose_oracle(case.truth.joints, case.library)
    rows[ORACLE] = scored(found, events, excluded)
    rows[ORACLE]["ms_per_frame"] = 0.0
    rows[ORACLE]["on_other_events"] = on_other_events(found, case, label)
    return {"label": label, "events": events, "excluded": excluded, "n_frames": n,
            "keyframes": case.note, "methods": rows}


def pose_distances(joints: np.ndarray, library: Library, idx) -> np.ndarray:
    """(N, len(idx)) distance of each frame's joints (N, J, 2+) to key frame i's joints over
    the joints of its half that it shows: both centred on their mean and scaled to unit RMS
    radius, then the mean joint distance (a pose, not an appearance)."""

    def unit(p):
        p = p - p.mean(axis=-2, keepdims=True)
        return p / np.maximum(np.sqrt((p ** 2).sum(-1).mean(-1)), 1e-9)[..., None, None]

    out = np.empty((len(joints), len(idx)))
    for c, i in enumerate(idx):
        k = library.keyframes[i]
        js = [j for j in half_joints(library.skeleton, k.half) if k.joints[j, 2] > 0]
        a = unit(k.joints[js, :2])
        b = unit(np.asarray(joints, np.float64)[:, js, :2])
        out[:, c] = np.linalg.norm(b - a, axis=2).mean(1)
    return out


def pose_oracle(joints: np.ndarray, library: Library) -> list[int]:
    """Stroke starts by the default aligned rule on ``pose_distances`` of the true joints:
    where the rule lands when the distances are those of the exact pose, so a miss here is
    the key frames' (another player's stroke, another phase at the labelled start), not the
    matcher's."""
    idx, offsets = stroke_keyframes(library, library.keyframes[0].name)
    return [int(f) for f in detect_strokes(pose_distances(joints, library, idx), offsets).frames]


def on_other_events(found, case: Case, label: str, tolerance: int = TOLERANCE) -> dict:
    """Detections within ``tolerance`` of another kind of event (a backhand reported as a
    forehand start), per label, with the number of those events."""
    out = {}
    for other in sorted({lab for _, lab in case.truth.events} - {label}):
        ev = [int(e) for e in case.truth.event_frames(other)]
        hits = sum(any(abs(f - e) <= tolerance for f in found) for e in ev)
        out[other] = {"fired": int(hits), "events": len(ev)}
    return out


def curves_for_plot(case: Case, analysis: Analysis, names: int = 4) -> dict:
    """The first key frames' own-cost curves (for the report's figure)."""
    res = analysis.results.own_costs
    return {case.library.keyframes[i].name: np.where(np.isfinite(res[:, i]), res[:, i],
                                                     np.nan).round(4).tolist()
            for i in range(min(names, res.shape[1]))}


GOLF_TOLERANCE = 4  # frames, as the golf phase labels are scored (docs/cross-person.md)
# (event label, how it is found): the top of the backswing by the distance curves of the
# top key frame and by motion at the onset of the movement from the top key frame's pose
# towards the impact's; the impact at that movement's end
GOLF_EVENTS = (("swing_top", "curves"), ("swing_top", "by motion, onset"),
               ("swing_impact", "by motion, end"))


def golf_event_figures(case: Case, analysis: Analysis, workers: int) -> dict:
    """The top of the backswing and the impact on a rendered golf swing
    (``cases.penn_golf_cases``: another golfer's key frames, named ``upper_top`` and so on),
    +/- GOLF_TOLERANCE frames: by `detect` and by `detect --by motion`."""
    from ..analysis import track
    from ..detection import detect_by_motion

    lib = case.library
    t = track(analysis, lib, workers=workers)
    found = {
        "curves": [int(d["frame"]) for d in detect(analysis, lib, "upper_top")["detections"]],
        "by motion, onset": [d["frame"] for d in
                             detect_by_motion(analysis, lib, t, "upper_top")["detections"]],
        "by motion, end": [d["frame"] for d in detect_by_motion(
            analysis, lib, t, "upper_top", at="end")["detections"]]}
    rows = {}
    for label, way in GOLF_EVENTS:
        events = [int(e) for e in case.truth.event_frames(label)]
        rows[f"{label} {way}"] = scored(found[way], events, [], GOLF_TOLERANCE)
    return {"tolerance": GOLF_TOLERANCE, "keyframes": case.note, "methods": rows}
