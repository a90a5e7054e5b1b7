"""Every tracking method of the report on one case, on the same frames, timed.

kfstudio (order-structure matcher) at each localisation level, kfstudio with shape context
in its place, and the baselines: open-loop transfer from the previous frame, pyramidal
Lucas-Kanade from the first frame, and the chosen key frame's joints copied without
transfer. The open-loop methods start from the reference joints of frame 0 (as a user
would initialise them by hand), which is therefore not scored.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..analysis import Analysis, analyse, track
from ..io import open_video
from ..track.baselines import keyframe_copy, lucas_kanade
from ..track.keyframes import body_box
from ..track.metrics import joint_errors, pck
from ..track.openloop import open_loop
from ..track.pipeline import PipelineOptions
from .cases import Case

GIVEN = "kfstudio full, true region"
METHOD_HELP = {
    "kfstudio transfer": "order-structure matcher, joints moved by support-point medians",
    "kfstudio prune": "+ V pruned by the head/body quadrangle tracker",
    "kfstudio chain": "+ chain prior with backward-simulation smoothing",
    "kfstudio full": "+ colour patches (the default)",
    "shape context full": "shape context (chi-squared + assignment) in place of order "
                          "structure, everything else as kfstudio full (key frames chosen "
                          "by the translation residual)",
    "shape context full, own cost": "the same, key frames chosen by shape context's own "
                                    "chi-squared cost (its better score on real frames, "
                                    "DESIGN section 7)",
    "open loop (previous frame)": "kfstudio's transfer from the previous frame's estimate "
                                  "instead of a key frame",
    "Lucas-Kanade": "cv2.calcOpticalFlowPyrLK of the joints from frame 0, 21 px window, "
                    "3 levels",
    "key-frame copy": "the chosen key frame's joints pasted into the frame's region, "
                      "no transfer",
    GIVEN: "kfstudio full with the region of interest from the reference joints instead of "
           "the template localiser (cross-player cases only: separates matching from "
           "localisation)",
}


@dataclass
class MethodRun:
    joints: np.ndarray  # (N, J, >=2)
    seconds: float  # wall time of the method on the whole video, matching included


def timed_analysis(case: Case, cache: str, workers: int, matcher: str, *, prune: bool = True,
                   boxes: np.ndarray | None = None) -> tuple[Analysis, float]:
    """The case analysed with ``matcher`` and the seconds it took."""
    t0 = time.perf_counter()
    a = analyse(case.video, case.library, PipelineOptions(matcher=matcher, prune=prune),
                workers=workers, cache_dir=cache, boxes=boxes)
    return a, time.perf_counter() - t0


def run_methods(case: Case, cache: str, workers: int,
                log: Callable[[str], None] = print) -> tuple[dict[str, MethodRun], dict]:
    """Every method's joints on ``case``, and the analyses made on the way as
    (Analysis, seconds) by matcher (the recognition figures reuse them)."""
    lib, runs, analyses = case.library, {}, {}

    def add(name: str, analysis: Analysis, t_match: float, level: str,
            score: str = "residual"):
        t0 = time.perf_counter()
        t = track(analysis, lib, level=level, score=score)
        runs[name] = MethodRun(t.joints, t_match + time.perf_counter() - t0)
        log(f"  {case.name}: {name} done")
        return t

    plain, t_plain = timed_analysis(case, cache, workers, "order", prune=False)
    t = add("kfstudio transfer", plain, t_plain, "transfer")
    t0 = time.perf_counter()
    copy = keyframe_copy(t.chosen, t.halves, lib, plain.boxes)
    runs["key-frame copy"] = MethodRun(copy, t_plain + time.perf_counter() - t0)
    pruned, t_pruned = timed_analysis(case, cache, workers, "order")
    analyses["order"] = (pruned, t_pruned)
    for level in ("prune", "chain", "full"):
        add(f"kfstudio {level}", pruned, t_pruned, level)
    if case.given_boxes:
        given, t_given = timed_analysis(case, cache, workers, "order",
                                        boxes=given_boxes(case, pruned.boxes))
        add(GIVEN, given, t_given, "full")
    sc, t_sc = timed_analysis(case, cache, workers, "shape-context")
    analyses["shape-context"] = (sc, t_sc)
    add("shape context full", sc, t_sc, "full")
    add("shape context full, own cost", sc, t_sc, "full", score="own")
    start = np.asarray(case.truth.joints[0], dtype=np.float64)
    start = np.column_stack([start[:, :2], np.ones(len(start)), np.ones(len(start))])
    t0 = time.perf_counter()
    with open_video(case.video) as video:
        ol = open_loop(iter(video), pruned.boxes, lib, start, PipelineOptions())
    runs["open loop (previous frame)"] = MethodRun(ol, time.perf_counter() - t0)
    t0 = time.perf_counter()
    with open_video(case.video) as video:
        lk = lucas_kanade(iter(video), start)
    runs["Lucas-Kanade"] = MethodRun(lk, time.perf_counter() - t0)
    log(f"  {case.name}: baselines done")
    return runs, analyses


def given_boxes(case: Case, fallback: np.ndarray) -> np.ndarray:
    """Torso-anchored regions of interest from the reference joints (``fallback`` where
    the torso is not seen)."""
    sk = case.library.skeleton
    out = np.array(fallback, dtype=np.float64)
    core = [sk.index(n) for n in ("neck", "r_hip", "l_hip", "r_shoulder", "l_shoulder")]
    for t, j in enumerate(case.truth.joints):
        if np.all(j[core, 2] > 0) and np.all(np.isfinite(j[core, :2])):
            out[t] = body_box(j, sk)
    return out


def tracking_figures(case: Case, runs: dict[str, MethodRun]) -> dict:
    """PCK@0.1/0.2 of the upper and lower body, mean px error per joint and ms per frame of
    every method on the case's scored frames."""
    frames = case.scored_frames()
    truth = case.truth
    sk = case.library.skeleton
    ref, boxes = truth.joints[frames], truth.boxes[frames]
    out = {}
    for name, run in runs.items():
        pred = np.asarray(run.joints)[frames]
        err = joint_errors(pred, ref)
        per_joint = np.array([np.nanmean(err[:, j]) if np.isfinite(err[:, j]).any() else np.nan
                              for j in range(err.shape[1])])
        row = {f"pck{int(a * 100):02d}_{half}": pck(pred, ref, boxes, a, ids)
               for half, ids in (("upper", sk.upper), ("lower", sk.lower)) for a in (0.1, 0.2)}
        row.update({
            "mean_error_upper": float(np.nanmean(err[:, list(sk.upper)])),
            "mean_error_lower": float(np.nanmean(err[:, list(sk.lower)])),
            "error_per_joint": {j: _num(v) for j, v in zip(sk.joints, per_joint, strict=True)},
            "ms_per_frame": 1000.0 * run.seconds / truth.n_frames,
            "error_over_time": [_num(v) for v in _row_means(err[:, list(sk.upper)])],
        })
        out[name] = row
    return {"frames": int(len(frames)), "n_frames": truth.n_frames, "reference":
            truth.source.get("kind", "synthetic"), "keyframes": case.note,
            "scored_frames": frames.tolist(), "methods": out}


def _row_means(err: np.ndarray) -> np.ndarray:
    ok = np.isfinite(err)
    return np.where(ok.any(axis=1), np.nansum(err, axis=1) / np.maximum(ok.sum(axis=1), 1),
                    np.nan)


def _num(v) -> float | None:
    return None if not np.isfinite(v) else round(float(v), 3)
