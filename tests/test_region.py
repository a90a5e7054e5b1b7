"""The region that follows the person, temporal fusion, the boxes reader, the virtual camera
and the key-frame-anchored baselines."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from kfstudio.evaluation.cases import SAMPLE
from kfstudio.io import open_video
from kfstudio.io.boxes import BoxesFormatError, read_boxes
from kfstudio.io.truth import Truth
from kfstudio.model import PROVENANCE
from kfstudio.synth.camera import CameraMotion, camera_path, move_truth
from kfstudio.track.baselines import anchored_lucas_kanade, interpolate_keyframes
from kfstudio.track.fusion import robust_smooth, smooth, smooth_reference
from kfstudio.track.region import (
    associate,
    box_iou,
    clip_boxes,
    follow_regions,
    from_state,
    median_flow,
    person_to_region,
    to_state,
)
from kfstudio.track.temporal import (
    FusionConfig,
    fuse_joints,
    joint_motions,
    joint_motions_reference,
)


# -- the smoother ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_rts_smoother_equals_the_dense_solution(seed):
    rng = np.random.default_rng(seed)
    n, d = int(rng.integers(2, 40)), 3
    y = rng.normal(0, 10, (n, d))
    r = rng.uniform(0.1, 5, (n, d))
    r[rng.random((n, d)) < 0.5] = np.inf  # unobserved frames
    r[0, 0] = 1.0  # every series observed at least once
    r[-1, 1] = r[n // 2, 2] = 2.0
    u = rng.normal(0, 2, (n - 1, d))
    q = rng.uniform(0.01, 3, (n - 1, d))
    m, p = smooth(y, r, u, q)
    m_ref, p_ref = smooth_reference(y, r, u, q)
    np.testing.assert_allclose(m, m_ref, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(p, p_ref, rtol=1e-5, atol=1e-6)


def test_smoother_carries_anchors_by_the_motion_and_rejects_an_outlier():
    n = 21
    truth = np.cumsum(np.r_[0.0, np.full(n - 1, 2.0)])[:, None]
    u = np.full((n - 1, 1), 2.0)
    q = np.full((n - 1, 1), 0.01)
    y = truth + np.random.default_rng(0).normal(0, 0.5, (n, 1))
    y[10] += 40.0  # a matcher's outlier
    r = np.full((n, 1), 0.25)
    m, _, w = robust_smooth(y, r, u, q)
    assert abs(m[10, 0] - truth[10, 0]) < 1.0
    assert w[10, 0] < 0.05 < w[3, 0]
    plain, _ = smooth(y, r, u, q)
    assert abs(plain[10, 0] - truth[10, 0]) > 1.0  # without the Student-t it is pulled


def test_smoother_refuses_bad_input():
    with pytest.raises(ValueError, match="motions"):
        smooth(np.zeros((3, 1)), np.ones((3, 1)), np.zeros((3, 1)), np.ones((3, 1)))
    with pytest.raises(ValueError, match="positive"):
        smooth(np.zeros((3, 1)), -np.ones((3, 1)), np.zeros((2, 1)), np.ones((2, 1)))


# -- boxes and the region tracker -----------------------------------------------------------
def test_box_state_round_trip_clip_and_iou():
    b = np.array([[10, 20, 50, 100], [0, 0, 5, 5]], float)
    np.testing.assert_allclose(from_state(to_state(b)), b, atol=1e-9)
    c = clip_boxes([[-10, -10, 30, 40], [900, 10, 950, 40]], (640, 360))
    np.testing.assert_allclose(c[0], [0, 0, 30, 40])
    assert c[1, 0] < c[1, 2] <= 640  # wholly outside: a 1 px box at the border
    assert box_iou(b, b).tolist() == [1.0, 1.0]
    assert box_iou([[0, 0, 10, 10]], [[5, 0, 15, 10]])[0] == pytest.approx(1 / 3)
    r = person_to_region([[100, 50, 160, 250]])[0]
    assert r[3] - r[1] == pytest.approx(1.22 * 200)
    with pytest.raises(ValueError, match="x1 > x0"):
        person_to_region([[10, 10, 5, 20]])


def _texture(rng, size=(240, 320)):
    img = rng.integers(0, 255, size).astype(np.uint8)
    return cv2.GaussianBlur(img, (5, 5), 1.5)


def _translated(image, dx, dy):
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(image, m, image.shape[::-1], borderMode=cv2.BORDER_REFLECT)


def test_median_flow_recovers_a_translation():
    rng = np.random.default_rng(1)
    a = _texture(rng)
    b = _translated(a, 3.0, -2.0)
    m = median_flow(a, b, (100, 60, 200, 200))
    assert m.ok
    assert m.dx == pytest.approx(3.0, abs=0.2) and m.dy == pytest.approx(-2.0, abs=0.2)
    assert abs(m.dlog) < 0.02
    flat = np.full((240, 320), 128, np.uint8)
    assert not median_flow(flat, flat, (100, 60, 200, 200)).ok


def _moving_square(n=30, step=(3.0, 1.0)):
    """A textured square moving over a textured background moving the other way (a
    panning camera)."""
    rng = np.random.default_rng(2)
    bg = _texture(rng, (400, 600))
    fg = _texture(rng, (120, 80))
    frames, boxes = [], []
    for t in range(n):
        img = _translated(bg, -1.0 * t, 0)[100:340, 100:420].copy()
        x, y = 60 + step[0] * t, 50 + step[1] * t
        img[int(y) : int(y) + 120, int(x) : int(x) + 80] = fg
        frames.append(img)
        boxes.append((x - 20, y - 20, x + 100, y + 140))
    return frames, np.array(boxes, float)


def test_region_follows_between_anchors_and_holds_them():
    frames, truth = _moving_square()
    anchors = {0: (truth[0], "keyframe"), 29: (truth[29], "user")}
    r = follow_regions(frames, (320, 240), anchors, fallback=None)
    iou = box_iou(r.boxes, clip_boxes(truth, (320, 240)))
    assert iou.min() > 0.85
    assert r.source_names()[0] == "keyframe" and r.source_names()[29] == "user"
    assert r.source_names()[15] == "tracked"
    assert r.confidence[0] > r.confidence[15]  # farthest from the anchors: least sure


def test_a_long_video_streams_its_frames_to_the_same_regions(monkeypatch):
    # over GREY_BUDGET the region stage holds no frames but reads the video again for each
    # motion pass, in batches of MOTION_BATCH pairs (three batches here): the same regions
    from kfstudio.track import region

    frames, truth = _moving_square(150, step=(1.0, 0.3))
    anchors = {0: (truth[0], "keyframe"), 149: (truth[149], "user")}
    reads = []

    def reread():
        reads.append(1)
        return iter(frames)

    held = follow_regions(iter(frames), (320, 240), anchors, n_frames=150, reread=reread)
    assert reads == []  # under the budget: held, not read again
    monkeypatch.setattr(region, "GREY_BUDGET", 0)
    streamed = follow_regions(iter(frames), (320, 240), anchors, n_frames=150, reread=reread)
    assert len(reads) == 2  # one reading per motion pass
    np.testing.assert_array_equal(streamed.boxes, held.boxes)
    np.testing.assert_array_equal(streamed.confidence, held.confidence)
    np.testing.assert_array_equal(streamed.source, held.source)
    assert box_iou(held.boxes, clip_boxes(truth, (320, 240))).min() > 0.7  # it follows
    with pytest.raises(ValueError, match="149 frames on a second reading, 150 on the first"):
        follow_regions(iter(frames), (320, 240), anchors, n_frames=150,
                       reread=lambda: iter(frames[:149]))


def test_region_with_one_anchor_tracks_forwards_and_backwards():
    frames, truth = _moving_square()
    r = follow_regions(frames, (320, 240), {15: (truth[15], "keyframe")})
    assert box_iou(r.boxes, clip_boxes(truth, (320, 240))).min() > 0.8


def test_region_without_anything_to_go_on():
    frames, _ = _moving_square(5)
    with pytest.raises(ValueError, match="nothing locates the person"):
        follow_regions(frames, (320, 240), {})
    fallback = np.tile([1.0, 2.0, 50.0, 80.0], (5, 1))
    r = follow_regions(frames, (320, 240), {}, fallback=lambda: fallback)
    assert r.source_names() == ["template"] * 5
    np.testing.assert_allclose(r.boxes, fallback)


def test_association_prefers_the_smooth_path_to_a_stronger_false_alarm():
    person = lambda t: np.array([100 + 2 * t, 50, 160 + 2 * t, 250], float)  # noqa: E731
    det = {}
    for t in range(0, 50, 5):
        boxes, scores = [person(t)], [1.0]
        if t == 25:  # a false alarm far away, scored higher
            boxes.append(np.array([400, 50, 460, 250], float))
            scores.append(1.6)
        det[t] = (np.array(boxes), np.array(scores))
    chosen = associate(det)
    assert sorted(chosen) == list(range(0, 50, 5))
    np.testing.assert_allclose(chosen[25][0], person(25))


# -- joints fused over time -----------------------------------------------------------------
def test_fusion_pulls_back_a_misplaced_joint_and_keeps_anchors():
    frames, truth = _moving_square(20)
    n = len(frames)
    centre = np.column_stack([(truth[:, 0] + truth[:, 2]) / 2, (truth[:, 1] + truth[:, 3]) / 2])
    joints = np.zeros((n, 1, 4))
    joints[:, 0, :2] = centre + np.random.default_rng(3).normal(0, 1.0, (n, 2))
    joints[:, 0, 2] = joints[:, 0, 3] = 1
    joints[9, 0, :2] += [45.0, -30.0]  # the matcher misplaces it on one frame
    prov = np.full((n, 1), PROVENANCE.index("matched"), np.uint8)
    prov[0] = prov[-1] = PROVENANCE.index("keyframe")
    joints[0, 0, :2], joints[-1, 0, :2] = centre[0], centre[-1]
    out, sd = fuse_joints(lambda: iter(frames), joints, prov, truth)
    err = np.hypot(*(out[:, 0, :2] - centre).T)
    assert err[9] < 3.0
    assert err.mean() < 1.5
    np.testing.assert_array_equal(out[[0, -1], 0, :2], centre[[0, -1]])
    assert sd[0, 0] == 0 and sd[10, 0] > 0
    assert np.all((out[:, 0, 3] > 0) & (out[:, 0, 3] <= 1))


def test_joint_motions_equal_the_joint_by_joint_reference():
    with open_video(SAMPLE / "video.mp4") as video:
        frames = [video[t] for t in range(60, 84)]
    rng = np.random.default_rng(5)
    points = rng.uniform([100, 60], [380, 330], (len(frames), 14, 2))
    points[5:9, 3] = [-500.0, -500.0]  # off the image: lost, no motion
    heights = rng.uniform(150, 250, len(frames))
    cfg = FusionConfig()
    ref = joint_motions_reference(iter(frames), points, heights, cfg)
    assert (ref[1][5:8, 3] == (cfg.lost_sd * heights[5:8]) ** 2).all()
    got = joint_motions(iter(frames), points, heights, cfg)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])


def test_region_motions_in_threads_equal_one_after_the_other():
    from kfstudio.track.region import RegionConfig, _motions, _motions_reference

    with open_video(SAMPLE / "video.mp4") as video:
        greys = [cv2.cvtColor(video[t], cv2.COLOR_BGR2GRAY) for t in range(100, 140)]
    rng = np.random.default_rng(3)
    x0 = rng.uniform(120, 180, len(greys))
    y0 = rng.uniform(50, 90, len(greys))
    boxes = np.column_stack([x0, y0, x0 + 150, y0 + 240])
    boxes[7] = [0, 0, 2, 2]  # too small to hold points: no motion, the lost spread
    cfg = RegionConfig()
    got, ref = _motions(greys, boxes, cfg, 1.0), _motions_reference(greys, boxes, cfg, 1.0)
    assert (ref[0] != 0).any()
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])


def test_held_median_is_the_median_of_the_held_entries():
    from kfstudio.track.flow import held_median

    rng = np.random.default_rng(11)
    for trial in range(400):
        j, r = int(rng.integers(1, 15)), int(rng.integers(1, 7))
        values = rng.normal(0, 3, (j, r, 2))
        if trial % 3 == 0:
            values = np.round(values)  # ties
        held = rng.random((j, r)) < rng.uniform(0.2, 1.0)
        held[np.arange(j), rng.integers(0, r, j)] = True  # at least one per row
        got, got_1d = held_median(values, held), held_median(values[:, :, 0], held)
        for x in range(j):
            np.testing.assert_array_equal(got[x], np.median(values[x, held[x]], axis=0))
            assert got_1d[x] == np.median(values[x, held[x], 0])


# -- baselines --------------------------------------------------------------------------------
def test_anchored_lucas_kanade_and_interpolation():
    frames, truth = _moving_square(21)
    centre = np.column_stack([(truth[:, 0] + truth[:, 2]) / 2, (truth[:, 1] + truth[:, 3]) / 2])
    anchors = {0: np.array([[*centre[0], 2]]), 20: np.array([[*centre[20], 2]])}
    lk = anchored_lucas_kanade(frames, anchors)
    assert np.hypot(*(lk[:, 0, :2] - centre).T).max() < 1.0
    lin = interpolate_keyframes(25, anchors)
    np.testing.assert_allclose(lin[10, 0, :2], (centre[0] + centre[20]) / 2)
    np.testing.assert_allclose(lin[24, 0, :2], centre[20])  # held after the last
    with pytest.raises(ValueError, match="anchor"):
        interpolate_keyframes(5, {})


# -- the virtual camera ------------------------------------------------------------------------
def test_virtual_camera_moves_the_joints_with_the_pixels():
    n, w, h = 12, 320, 240
    joints = np.zeros((n, 2, 3))
    joints[:, 0] = [160, 120, 2]
    joints[:, 1] = [40, 30, 2]
    boxes = np.tile([100.0, 60, 220, 200], (n, 1))
    truth = Truth(25.0, w, h, ("a", "b"), (("a", "b"),), joints, boxes, (), {})
    maps = camera_path(truth, CameraMotion(), seed=4)
    moved = move_truth(truth, maps)
    for t in (0, 7):
        img = np.zeros((h, w), np.uint8)
        img[118:123, 158:163] = 255  # a dot at joint a
        out = cv2.warpAffine(img, maps[t], (w, h))
        ys, xs = np.nonzero(out > 128)
        assert np.hypot(xs.mean() - moved.joints[t, 0, 0], ys.mean() - moved.joints[t, 0, 1]) < 1
    assert np.any(maps[:, 0, 0] > 1.05)  # it zooms
    seen_b = moved.joints[:, 1, 2]
    xb, yb = moved.joints[:, 1, 0], moved.joints[:, 1, 1]
    outside = (xb < 0) | (xb >= w) | (yb < 0) | (yb >= h)
    assert np.all(seen_b[outside] == 0)


# -- the boxes file --------------------------------------------------------------------------
def test_boxes_from_csv_and_coco(tmp_path):
    p = tmp_path / "b.csv"
    p.write_text("frame,x0,y0,x1,y1\n3,10,20,50,120\n7,11,21,51,121\n")
    assert read_boxes(p) == {3: (10.0, 20.0, 50.0, 120.0), 7: (11.0, 21.0, 51.0, 121.0)}
    coco = {"images": [{"id": 1, "frame_index": 0}, {"id": 2, "frame_index": 5}],
            "annotations": [{"image_id": 2, "bbox": [10, 20, 40, 100]}]}
    j = tmp_path / "b.json"
    j.write_text(json.dumps(coco))
    assert read_boxes(j) == {5: (10.0, 20.0, 50.0, 120.0)}


@pytest.mark.parametrize(("text", "message"), [
    ("frame,x0,y0,x1,y1\n", "holds no boxes"),
    ("1,2,3\n", "expected frame,x0,y0,x1,y1"),
    ("-1,0,0,10,10\n", "integer >= 0"),
    ("1.5,0,0,10,10\n", "integer >= 0"),
    ("1,0,0,nan,10\n", "not finite"),
    ("1,10,0,5,10\n", "x1 > x0"),
    ("1,a,0,5,10\n", "4 numbers"),
    ('{"annotations": [{"image_id": 9, "bbox": [0, 0, 1, 1]}]}', "names no listed image"),
    ('{"foo": 1}', "expected COCO"),
    ('[{"frame": 1, "bbox": [0, 0]}]', "bbox must be"),
    ("{", "not valid JSON"),
])
def test_bad_boxes_files_are_refused_with_the_reason(tmp_path, text, message):
    p = tmp_path / "b.csv"
    p.write_text(text)
    with pytest.raises(BoxesFormatError, match=message):
        read_boxes(p)


def test_boxes_beyond_the_video_are_refused(tmp_path):
    p = tmp_path / "b.csv"
    p.write_text("99,0,0,10,10\n")
    with pytest.raises(BoxesFormatError, match="beyond the video's 10 frames"):
        read_boxes(p, n_frames=10)


def test_detector_windows_do_not_depend_on_the_order_opencv_returns_them(monkeypatch):
    # OpenCV's HOG searches its scales in threads and returns the windows in the order they
    # finished; the windows, and the person found from them, must not depend on that order
    from kfstudio.track import region

    rng = np.random.default_rng(4)
    rects = rng.integers(0, 200, (12, 4)) + [0, 0, 64, 128]
    rects[5] = rects[2]  # two windows of one size at one place: a tie to break
    scores = rng.random(12).round(1)  # ties in score too

    class Shuffled:
        def __init__(self, seed):
            self.rng = np.random.default_rng(seed)

        def detectMultiScale(self, image, **kw):
            p = self.rng.permutation(len(rects))
            return rects[p].copy(), scores[p, None].copy()

    image = np.zeros((360, 640, 3), np.uint8)
    seen = []
    for seed in range(6):
        monkeypatch.setattr(region, "_HOG", [Shuffled(seed)])
        seen.append(region._windows(image, 0.0))
    for other in seen[1:]:
        for a, b in zip(seen[0], other, strict=True):
            np.testing.assert_array_equal(a, b)
    corners = np.column_stack([rects[:, :2], rects[:, :2] + rects[:, 2:]])
    assert sorted(map(tuple, seen[0][0])) == sorted(map(tuple, corners.astype(float)))
    monkeypatch.undo()

    # the person finder's own scan: its levels' windows in any order give the same people
    frame = _sample_frames((200,))[0]
    found = region._scan(frame, region.GROW_THRESHOLD)
    people = []
    for seed in range(4):
        p = np.random.default_rng(seed).permutation(len(found[1]))
        monkeypatch.setattr(region, "_scan", lambda image, t, p=p: (found[0][p], found[1][p]))
        people.append(region.detect_people(frame))
    assert len(people[0][0])
    for other in people[1:]:
        for a, b in zip(people[0], other, strict=True):
            np.testing.assert_array_equal(a, b)


def _sample_frames(frames) -> list[np.ndarray]:
    with open_video(SAMPLE / "video.mp4") as video:
        return [video[f] for f in frames]


def test_one_detector_scan_gives_both_passes_exactly_as_opencv(monkeypatch):
    # _window_passes scans once at the permissive threshold and groups twice; it must equal
    # OpenCV's detectMultiScale at 0 and at GROW_THRESHOLD (the reference), on real frames,
    # upscaled as the person finder upscales small ones, and with the person cut by the
    # image's border (windows clipped after grouping)
    from kfstudio.track import region

    images = _sample_frames((0, 120, 240, 360, 480, 600))
    images.append(images[1][40:300, 150:400])  # the player against the border
    images.append(cv2.resize(images[2], None, fx=0.6, fy=0.6))
    images.append(cv2.resize(images[3][:, 100:380], None, fx=1.4, fy=1.4))
    found_any = 0
    for image in images:
        (boxes, scores), larger = region._window_passes(image)
        ref_boxes, ref_scores = region._windows(image, 0.0)
        np.testing.assert_array_equal(boxes, ref_boxes)
        np.testing.assert_allclose(scores, ref_scores, rtol=1e-6)
        want = region._windows(image, region.GROW_THRESHOLD)[0] if len(ref_boxes) else \
            np.zeros((0, 4))
        np.testing.assert_array_equal(larger, want)
        found_any += len(ref_boxes) > 0
    assert found_any >= 5  # the check saw people, not only empty frames
    # the windows are compared in blocks of rows (a 4K frame has thousands): any block size
    # gives the same groups
    monkeypatch.setattr(region, "GROUP_BLOCK", 7)
    for image in images[:3]:
        (boxes, scores), larger = region._window_passes(image)
        np.testing.assert_array_equal(boxes, region._windows(image, 0.0)[0])
        if len(boxes):
            np.testing.assert_array_equal(larger, region._windows(image,
                                                                  region.GROW_THRESHOLD)[0])


def test_detector_pyramid_is_opencvs():
    from kfstudio.track import region

    assert region._pyramid((64, 128)) == [1.0]
    assert region._pyramid((10, 10)) == [1.0]  # too small: one level, as OpenCV keeps
    levels = region._pyramid((480, 360))
    assert levels[0] == 1.0 and np.allclose(np.diff(np.log(levels)), np.log(1.05))
    assert round(360 / levels[-1]) >= 128 > round(360 / (levels[-1] * 1.05))
    assert len(region._pyramid((10**6, 10**6))) == region.HOG_LEVELS


def test_the_person_finder_runs_more_often_between_the_anchors_than_beyond_them(monkeypatch):
    """track.region.finder_frames, and follow_regions asking the finder on those frames:
    every 5th frame between the first and the last anchor, every 10th before and after,
    every 5th where nothing anchors the region."""
    from kfstudio.track import region as R

    cfg = R.RegionConfig()
    finds = R.finder_frames({20: None, 60: None}, cfg)
    assert [t for t in range(100) if finds(t)] == [0, 10, 20, 25, 30, 35, 40, 45, 50, 55,
                                                     60, 70, 80, 90]
    alone = R.finder_frames({}, cfg)
    assert [t for t in range(20) if alone(t)] == [0, 5, 10, 15]
    assert R.finder_frames({-1: None}, cfg)(5)  # another video's key frame anchors nothing
    with pytest.raises(ValueError, match="detect_stride_between"):
        R.RegionConfig(detect_stride_between=0)
    asked = []
    monkeypatch.setattr(R, "detect_people",
                        lambda image, grow: asked.append(1) or (np.zeros((0, 4)), np.zeros(0)))
    frames = [np.zeros((40, 40, 3), np.uint8)] * 30
    box = np.array([5.0, 5.0, 30.0, 35.0])
    R.follow_regions(frames, (40, 40), {3: (box, "keyframe"), 25: (box, "keyframe")})
    assert len(asked) == len([t for t in range(30) if R.finder_frames({3: 0, 25: 0}, cfg)(t)])


def test_regions_say_how_often_the_finder_found_the_person(monkeypatch):
    """Regions.searched and found_share: the frames the finder searched (every 5th where
    nothing anchors the region) and the share of them whose detection observed the region;
    where an anchor fixes the region the share is not asked for (None)."""
    from kfstudio.track import region as R

    hits = {0, 10}  # of the searched 0, 5, ..., 45 the person is found on two
    window = np.array([[8.0, 4.0, 32.0, 52.0]])

    def finder(image, grow):
        t = int(image[0, 0, 0])
        return (window, np.array([2.0])) if t in hits else (np.zeros((0, 4)), np.zeros(0))

    monkeypatch.setattr(R, "detect_people", finder)
    frames = [np.full((60, 40, 3), t, np.uint8) for t in range(50)]
    alone = R.follow_regions(frames, (40, 60), {})
    assert np.flatnonzero(alone.searched).tolist() == list(range(0, 50, 5))
    assert alone.found_share() == pytest.approx(0.2)
    assert set(np.flatnonzero(alone.source == R.REGION_SOURCES.index("detected"))) == hits
    box = np.array([5.0, 5.0, 30.0, 35.0])
    anchored = R.follow_regions(frames, (40, 60), {3: (box, "keyframe")})
    assert anchored.searched.any() and anchored.found_share() is None  # anchored: not asked
    given = R.Regions(np.zeros((4, 4)), np.zeros(4, np.uint8), np.ones(4))
    assert given.found_share() is None


def test_the_region_line_says_how_often_the_finder_found_the_person():
    """The CLI's region line counts the frames the finder searched and found the person on
    where nothing anchors the region, and says nothing of it where something does."""
    from types import SimpleNamespace

    from kfstudio.cli_pipeline import region_summary
    from kfstudio.track.region import REGION_SOURCES, Regions

    n = 20
    source = np.full(n, REGION_SOURCES.index("tracked"), np.uint8)
    source[[0, 10]] = REGION_SOURCES.index("detected")
    searched = np.arange(n) % 5 == 0
    alone = Regions(np.zeros((n, 4)), source, np.ones(n), searched=searched)

    def line(regions):
        return region_summary(SimpleNamespace(regions=regions,
                                              empty_frames=lambda: np.zeros(0, int)))

    assert "found the person on 2 of the 4 frames it searched" in line(alone)
    anchored = source.copy()
    anchored[5] = REGION_SOURCES.index("keyframe")
    assert "frames it searched" not in line(Regions(np.zeros((n, 4)), anchored, np.ones(n),
                                                    searched=searched))
