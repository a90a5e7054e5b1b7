"""The stroke rule: time-scale search, robust scores, confidence."""

from __future__ import annotations

import numpy as np
import pytest

from kfstudio.track.recognise import (
    SCALES,
    SEARCH_SLACK,
    Z_MAX_SEARCH,
    detect_strokes,
    find_minima,
    robust_z,
    stroke_score,
)

SEARCH = {"scales": SCALES, "slack": SEARCH_SLACK, "z_max": Z_MAX_SEARCH, "normalise": "z"}
AT_SPEED = {"normalise": "z", "z_max": -2.5}
CALIBRATED = {**SEARCH, "permutations": 200, "p_max": 0.05}


def _curves(starts, durations, n=600, offsets=(0, 10, 20, 30), seed=0):
    """Curves of 4 key frames: low where a stroke of the given duration (x the key frames')
    passes through each key frame's pose, noise elsewhere."""
    rng = np.random.default_rng(seed)
    curves = 1.0 + 0.1 * rng.standard_normal((n, len(offsets)))
    for s, d in zip(starts, durations, strict=True):
        for k, off in enumerate(offsets):
            t = int(round(s + d * off))
            curves[max(t - 1, 0) : t + 2, k] -= 0.6
    return curves, list(offsets)


def _minima_reference(c, sep, prom):
    """find_minima by its definition: local minima (a flat stretch counts once, at its
    middle; none at or reaching the first or last frame), the deepest of any closer than
    ``sep`` kept, then those that rise by prom x (p90 - p10) on both sides: to the highest
    point before the curve goes below the minimum, or to the curve's maximum where it never
    does before the video's end (the outside counts as the maximum)."""
    c = np.asarray(c, float)
    n, spread = len(c), np.percentile(c, 90) - np.percentile(c, 10)
    cands, i = [], 1
    while i < n - 1:
        j = i
        while j + 1 < n and c[j + 1] == c[i]:
            j += 1
        if c[i - 1] > c[i] and j < n - 1 and c[j + 1] > c[i]:
            cands.append((i + j) // 2)
        i = j + 1
    kept = []
    for p in sorted(cands, key=lambda p: (c[p], p)):
        if all(abs(p - q) >= sep for q in kept):
            kept.append(p)
    out = []
    for p in kept:
        ridges = []
        for side in (c[:p][::-1], c[p + 1:]):
            lower = np.flatnonzero(side < c[p])
            ridges.append(side[: lower[0]].max(initial=c[p]) if len(lower) else c.max())
        if min(ridges) - c[p] >= prom * spread:
            out.append(p)
    return sorted(out)


def test_minima_near_the_ends_count_on_the_side_inside_the_video():
    n = 60
    c = np.where(np.arange(n) % 2, 1.0, 1.2)  # a ripple (spread 0.2) that never stands out
    for at in (1, 30, 58):  # a minimum a frame into the video, one inside, one before the end
        c[at] = 0.0
    assert find_minima(c, min_separation=5, prominence=2.0).tolist() == [1, 30, 58]
    # the first and last frames, and a flat stretch that reaches an end, are never minima:
    # the curve may go on falling outside the video
    ramp = np.linspace(0.0, 1.0, n)
    assert find_minima(ramp, min_separation=5).size == 0
    assert find_minima(ramp[::-1], min_separation=5).size == 0
    tail = np.r_[np.ones(40), np.full(20, 0.2)]
    assert find_minima(tail, min_separation=5).size == 0


def test_find_minima_agrees_with_its_definition_on_random_curves():
    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(5, 120))
        c = np.round(np.cumsum(rng.normal(size=n)), 1)  # rounded: flat stretches happen
        sep, prom = int(rng.integers(1, 15)), float(rng.uniform(0.0, 1.0))
        assert find_minima(c, min_separation=sep, prominence=prom).tolist() == \
            _minima_reference(c, sep, prom)


def test_strokes_at_any_speed_are_found_with_their_speed():
    starts, scales = [50, 200, 420], [1.0, 3.0, 0.4]  # normal, 0.33x slow motion, fast
    curves, offsets = _curves(starts, scales)
    found = detect_strokes(curves, offsets, **CALIBRATED)
    assert np.all(np.abs(np.sort(found.frames) - starts) <= 1)
    order = np.argsort(found.frames)
    # the speed to within 25%: the dips are clipped, so neighbouring scales fit alike
    np.testing.assert_allclose(found.speed[order], 1 / np.asarray(scales), rtol=0.25)
    assert np.all(found.confidence > 0.95) and np.all(found.score < -2)
    # a fixed-speed rule misses the slow stroke
    fixed = detect_strokes(curves, offsets, **AT_SPEED)
    assert not np.any(np.abs(fixed.frames - 200) <= 1)


def test_noise_alone_gives_no_confident_stroke():
    curves, offsets = _curves([], [], seed=3)
    assert len(detect_strokes(curves, offsets, **SEARCH).frames) == 0  # none scores so low
    assert len(detect_strokes(curves, offsets, **CALIBRATED).frames) == 0
    every = detect_strokes(curves, offsets, **{**CALIBRATED, "p_max": 1.0, "z_max": np.inf})
    assert len(every.frames) > 0 and np.all(every.confidence < 0.95)


def test_one_pose_alone_scores_far_weaker_than_a_stroke():
    # the rest pose (first key frame) seen often, the whole stroke once, at frame 300
    curves, offsets = _curves([300], [1.0], seed=4)
    for t in range(30, 600, 60):
        if abs(t - 300) > 40:
            curves[t : t + 3, 0] -= 0.6
    found = detect_strokes(curves, offsets, **AT_SPEED)
    assert np.any(np.abs(found.frames - 300) <= 1)
    true = found.score[np.abs(found.frames - 300) <= 1].min()
    others = found.score[np.abs(found.frames - 300) > 1]
    assert np.all(others > true + 1.0)


def test_robust_z_is_invariant_to_the_curve_scale():
    rng = np.random.default_rng(5)
    c = rng.standard_normal(300)
    np.testing.assert_allclose(robust_z(c), robust_z(40 * c + 7))
    c[10] = np.inf
    assert np.isfinite(robust_z(c)).all()


@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0])
def test_best_scale_is_the_strokes(scale):
    curves, offsets = _curves([100], [scale])
    score, best = stroke_score(curves, offsets, SCALES, SEARCH_SLACK, "z")
    assert best[100] == pytest.approx(scale, rel=0.15)
    assert abs(int(np.argmin(score)) - 100) <= 1


def test_detect_takes_the_mirrored_stroke_when_it_fits_better():
    from pathlib import Path

    from kfstudio.analysis import Analysis
    from kfstudio.detection import detect, stroke_keyframes
    from kfstudio.io.library import read_library
    from kfstudio.track.keyframes import with_mirrors
    from kfstudio.track.pipeline import FrameResults
    from kfstudio.track.region import Regions

    lib = with_mirrors(read_library(Path(__file__).resolve().parents[1] / "sample_data"
                                    / "forehand" / "library.kfl"))
    names = lib.names()
    idx, offsets = stroke_keyframes(lib, "forehand_start_mirrored")
    assert all(lib.keyframes[i].mirrored for i in idx) and len(idx) >= 2
    n = 600
    rng = np.random.default_rng(0)
    own = 1.0 + 0.1 * rng.standard_normal((n, len(names)))
    for start in (100, 400):  # a left-handed player: only the mirrored stroke fits
        for i, off in zip(idx, offsets, strict=True):
            own[start + off - 1 : start + off + 2, i] -= 0.6
    # a region of 200 edge points a half: the strokes' frames agree in many pairs (track.fit)
    results = FrameResults(own, own, np.zeros((n, len(names), 14, 4)), np.full((n, 2), 200))
    regions = Regions(np.zeros((n, 4)), np.zeros(n, np.uint8), np.ones(n))
    a = Analysis("v.mp4", 25.0, (480, 360), np.zeros((n, 4)), None, results, (), regions)
    out = detect(a, lib, speeds=(0.3, 3.3))
    assert out["keyframe"] == "forehand_start_mirrored" and out["mirrored"]
    assert len(out["detections"]) == 2
    assert all(abs(d["frame"] - s) <= 1 for d, s in zip(out["detections"], (100, 400),
                                                        strict=True))
    # speeds within one step of the scale grid (10%)
    assert all(d["score"] <= Z_MAX_SEARCH and 0.85 < d["speed"] < 1.15 for d in out["detections"])
    default = detect(a, lib)  # at the key frames' speed, no absolute threshold
    assert default["keyframe"] == "forehand_start_mirrored"
    assert {100, 400} <= {d["frame"] for d in default["detections"]} | {
        d["frame"] - 1 for d in default["detections"]} | {
        d["frame"] + 1 for d in default["detections"]}
    plain = detect(a, lib, "forehand_start_mirrored")
    assert plain["keyframe"] == "forehand_start_mirrored"
    # a higher prominence keeps the two strokes (they stand out by far more than the noise)
    # and drops noise minima; an impossible one keeps nothing
    strict = [d["frame"] for d in detect(a, lib, prominence=1.5)["detections"]]
    assert len(strict) < len(default["detections"])
    assert all(any(abs(f - s) <= 1 for f in strict) for s in (100, 400))
    assert detect(a, lib, prominence=50.0)["detections"] == []
    with pytest.raises(ValueError, match="prominence"):
        detect(a, lib, prominence=0.0)


def test_events_of_several_libraries_become_one_labelled_list():
    from kfstudio.detection import merge_events

    fore = {"keyframe": "forehand_start", "span": 20, "detections": [
        {"frame": 100, "speed": 1.0, "score": -5.0},
        {"frame": 300, "speed": 0.5, "score": -4.0}]}
    back = {"keyframe": "backhand_start_mirrored", "span": 20, "detections": [
        {"frame": 104, "speed": 1.0, "score": -4.5},  # the same stroke, a worse fit
        {"frame": 200, "speed": 1.0, "score": -6.0}]}
    events = merge_events({"f.kfl": fore, "b.kfl": back})
    assert [(e["frame"], e["label"]) for e in events] == [
        (100, "forehand_start"), (200, "backhand_start"), (300, "forehand_start")]
    assert events[1]["library"] == "b.kfl" and events[2]["speed"] == 0.5


def test_the_frame_to_check_is_uncertain_or_jumpy_and_far_from_fixed_frames():
    from kfstudio.track.suggest import GAP, suggest_frame

    rng = np.random.default_rng(0)
    n = 100
    joints = np.zeros((n, 14, 4))
    joints[:, :, 0] = np.linspace(0, 50, n)[:, None] + rng.normal(0, 0.1, (n, 14))
    joints[:, :, 1] = 100.0
    joints[:, :, 2], joints[:, :, 3] = 1.0, 0.9
    boxes = np.tile([0.0, 0.0, 100.0, 200.0], (n, 1))
    joints[70, :, 0] += 30.0  # a jump: the joints left their neighbours
    assert suggest_frame(joints, boxes, {0, 99}) == 70
    assert suggest_frame(joints, boxes, {0, 69, 99}) != 70  # fixed nearby: not again
    joints[70, :, 0] -= 30.0
    joints[30, :, 3] = 0.1  # unsure
    assert suggest_frame(joints, boxes, {0, 99}) == 30
    assert suggest_frame(joints, boxes, set(range(0, n, GAP))) is None


def test_a_frame_beside_a_fixed_one_is_suggested_once_a_joint_moved_far_from_it():
    """In a fast stroke a correction does not reach the next frame: where a joint travelled
    MOTION_GAP from every fixed frame, a frame within GAP of one is suggested, after every
    frame further away; where the joints stood still, never."""
    from kfstudio.track.suggest import GAP, MOTION_GAP, anchor_distances, suggest_frame

    n = 40
    joints = np.zeros((n, 14, 4))
    joints[:, :, 1] = 100.0
    joints[:, :, 2], joints[:, :, 3] = 1.0, 0.9
    boxes = np.tile([0.0, 0.0, 100.0, 200.0], (n, 1))
    fixed = set(range(0, n, GAP + 1))  # every frame within GAP of a fixed one
    assert suggest_frame(joints, boxes, fixed) is None  # nothing moved
    # one wrist sweeps 2 x MOTION_GAP x the height a frame over frames 20-24
    joints[21:, 6, 0] = np.minimum(np.arange(1, n - 20), 4) * 2 * MOTION_GAP * 200
    frames, moved = anchor_distances(joints, boxes, fixed)
    assert frames.max() <= GAP and moved[22] >= MOTION_GAP and moved[30] == 0
    joints[22, :, 3] = 0.3  # and the frame there is unsure
    assert suggest_frame(joints, boxes, fixed) == 22
    assert suggest_frame(joints, boxes, fixed | {21, 22, 23}) is None
