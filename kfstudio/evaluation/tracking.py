"""Every tracking method of the report on one case, on the same frames, timed.

kfstudio (order-structure matcher) at its default (region that follows the person, full
localisation, joints fused over time) and at each localisation level without the temporal
fusion, kfstudio with shape context in its place, and the baselines: open-loop transfer from
the previous frame, pyramidal Lucas-Kanade from the first frame, Lucas-Kanade anchored at the
key frames, linear interpolation of the key frames (these two only where the key frames are
the video's own) and the chosen key frame's joints copied without transfer. The open-loop
methods start from the reference joints of frame 0 (as a user would initialise them by
hand), which is therefore not scored.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

from ..analysis import Analysis, analyse, own_keyframes, track
from ..io import open_video
from ..track.baselines import (
    anchored_lucas_kanade,
    interpolate_keyframes,
    keyframe_copy,
    lucas_kanade,
)
from ..track.keyframes import body_box, half_joints
from ..track.metrics import joint_errors, pck
from ..track.openloop import open_loop
from ..track.pipeline import PipelineOptions
from ..track.region import box_iou, clip_boxes
from .cases import Case

GIVEN = "kfstudio default, true region"
DEFAULT = "kfstudio default"
METHOD_HELP = {
    DEFAULT: "region following the person, full localisation, joints fused over time with "
             "their optical flow (what `kfstudio track` does)",
    "kfstudio transfer": "the same region, no temporal fusion; joints moved by "
                         "support-point medians",
    "kfstudio prune": "+ V pruned by the head/body quadrangle tracker",
    "kfstudio chain": "+ chain prior with backward-simulation smoothing",
    "kfstudio full": "+ colour patches: the new region only, no temporal fusion",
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
    "anchored Lucas-Kanade": "the same LK from every own key frame forwards and backwards, "
                             "each frame blending its two neighbouring key frames' tracks by "
                             "temporal distance (VATIC's idea in its simplest form)",
    "linear interpolation": "the own key frames' joints interpolated linearly (what CVAT "
                            "does between key frames)",
    "key-frame copy": "the chosen key frame's joints pasted into the frame's region, "
                      "no transfer",
    GIVEN: "kfstudio default with the region of interest from the reference joints instead "
           "of its own (cross-player cases only: separates matching from localisation)",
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
            score: str = "residual", fuse: bool = False):
        t0 = time.perf_counter()
        t = track(analysis, lib, level=level, score=score, fuse=fuse, workers=workers)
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
    add(DEFAULT, pruned, t_pruned, "full", fuse=True)
    if case.given_boxes:
        given, t_given = timed_analysis(case, cache, workers, "order",
                                        boxes=given_boxes(case, pruned.boxes))
        add(GIVEN, given, t_given, "full", fuse=True)
    sc, t_sc = timed_analysis(case, cache, workers, "shape-context")
    analyses["shape-context"] = (sc, t_sc)
    add("shape context full", sc, t_sc, "full", fuse=True)
    add("shape context full, own cost", sc, t_sc, "full", score="own", fuse=True)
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
    anchors = own_anchors(case)
    if anchors:
        t0 = time.perf_counter()
        with open_video(case.video) as video:
            alk = anchored_lucas_kanade(iter(video), anchors)
        runs["anchored Lucas-Kanade"] = MethodRun(alk, time.perf_counter() - t0)
        t0 = time.perf_counter()
        runs["linear interpolation"] = MethodRun(
            interpolate_keyframes(case.truth.n_frames, anchors), time.perf_counter() - t0)
    log(f"  {case.name}: baselines done")
    return runs, analyses


def own_anchors(case: Case) -> dict[int, np.ndarray]:
    """Joints (J, 3) of every frame that holds own key frames (upper and lower merged)."""
    sk = case.library.skeleton
    out: dict[int, np.ndarray] = {}
    for f, ks in own_keyframes(case.library, case.video).items():
        j = np.array(case.truth.joints[f], dtype=np.float64)[:, :3]
        j[:, 2] = 0
        for k in ks:
            ids = list(half_joints(sk, k.half))
            j[ids] = k.joints[ids]
        out[f] = j
    return out


def truth_regions(case: Case) -> np.ndarray:
    """(N, 4) the true region of interest (``body_box`` of the reference joints, clipped to
    the image; NaN where the torso is not seen)."""
    sk = case.library.skeleton
    core = [sk.index(n) for n in ("neck", "r_hip", "l_hip", "r_shoulder", "l_shoulder")]
    out = np.full((case.truth.n_frames, 4), np.nan)
    for t, j in enumerate(case.truth.joints):
        if np.all(j[core, 2] > 0) and np.all(np.isfinite(j[core, :2])):
            out[t] = body_box(j, sk)
    ok = np.isfinite(out[:, 0])
    out[ok] = clip_boxes(out[ok], (case.truth.width, case.truth.height))
    return out


def region_figures(case: Case, analysis: Analysis) -> dict:
    """How well kfstudio's region follows the true one on the scored frames."""
    frames = case.scored_frames()
    ref = truth_regions(case)[frames]
    ok = np.isfinite(ref[:, 0])
    iou = box_iou(analysis.boxes[frames][ok], ref[ok])
    names = analysis.regions.source_names()
    return {"iou_mean": _num(iou.mean()) if len(iou) else None,
            "iou_share_07": _num((iou >= 0.7).mean()) if len(iou) else None,
            "empty_frames": len(analysis.empty_frames()),
            "sources": {s: names.count(s) for s in sorted(set(names))}}


def confidence_figures(case: Case, joints: np.ndarray) -> dict:
    """Spearman rank correlation of joint confidence with joint error on the scored frames
    (negative: confident joints are the accurate ones)."""
    frames = case.scored_frames()
    err = joint_errors(np.asarray(joints)[frames], case.truth.joints[frames])
    conf = np.asarray(joints)[frames][:, :, 3]
    ok = np.isfinite(err) & np.isfinite(conf)
    if ok.sum() < 10:
        return {"spearman": None}
    return {"spearman": _num(spearmanr(conf[ok], err[ok]).statistic), "n": int(ok.sum())}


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
