"""A library on another person: the key-frame skeleton placed on the region, the key frame
chosen by how the region looks, detector windows grown to the whole person, and the fit by
look; each checked by hand-made cases, and end to end on a real golfer with another
golfer's library (skipped without the shared data)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kfstudio.model import PROVENANCE, EdgeSet, Keyframe, Library, Skeleton
from kfstudio.track.appearance import appearance_distances, descriptor, region_crop
from kfstudio.track.fit import (
    FIT_PAIRS,
    FOUND_SHARE,
    LOOK_FIT,
    LOOK_ZERO,
    library_fit,
    look_fit,
)
from kfstudio.track.pipeline import (
    BODY_CORNERS,
    MIN_BODY_ASPECT,
    PLACE_TAU,
    FrameResults,
    body_aspect,
    build_track,
    choose_keyframes,
    on_body,
)
from kfstudio.track.region import grow_windows
from kfstudio.track.transfer import placed, placed_blend, placed_blend_spread

SK = Skeleton.person()


def _keyframe(name: str, box, crop=None, n_edges: int = 100, seed: int = 0) -> Keyframe:
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = box
    joints = np.column_stack([rng.uniform(x0, x1, len(SK.joints)),
                              rng.uniform(y0, y1, len(SK.joints)), np.ones(len(SK.joints))])
    edges = EdgeSet(rng.uniform(0, 100, (n_edges, 2)), rng.uniform(0, np.pi, n_edges))
    return Keyframe(name, "whole", "v.mp4", 0, tuple(map(float, box)), edges, joints,
                    tuple(np.zeros(0, np.int64) for _ in SK.joints), crop=crop)


def test_placed_is_the_similarity_between_the_regions():
    k = _keyframe("a", (10, 20, 74, 120))
    np.testing.assert_allclose(placed(k, k.box), k.joints)
    # twice as tall, centred elsewhere: every joint's offset from the centre doubles
    out = placed(k, (100, 100, 228, 300))
    centre_k, centre = np.array([42.0, 70.0]), np.array([164.0, 200.0])
    np.testing.assert_allclose(out[:, :2] - centre, 2 * (k.joints[:, :2] - centre_k))
    np.testing.assert_array_equal(out[:, 2], k.joints[:, 2])


def test_placed_blend_is_the_look_weighted_mean_of_the_nearest():
    a, b, c = (_keyframe(n, (0, 0, 64, 100), seed=s) for n, s in (("a", 1), ("b", 2), ("c", 3)))
    box = (10, 20, 42, 70)
    pa, pb, pc = (placed(k, box) for k in (a, b, c))
    # the nearest alone: itself
    np.testing.assert_allclose(placed_blend([a, b, c], box, [0.3, 0.2, 0.5], 1, 0.05), pb)
    # two at the same distance: their mean; a third beyond ``nearest`` counts for nothing
    two = placed_blend([a, b, c], box, [0.1, 0.3, 0.1], 2, 0.05)
    np.testing.assert_allclose(two[:, :2], (pa[:, :2] + pc[:, :2]) / 2)
    # weights exp(-(d - d_min) / tau), by a plain loop
    d = np.array([0.25, 0.20, np.inf])
    w = np.exp(-(d[:2] - 0.20) / 0.05)
    want = (w[0] * pa[:, :2] + w[1] * pb[:, :2]) / w.sum()
    np.testing.assert_allclose(placed_blend([a, b, c], box, d, 8, 0.05)[:, :2], want)
    # a joint one key frame does not show is the mean of those that show it
    hidden = Keyframe(a.name, a.half, a.source, a.frame, a.box, a.edges,
                      np.column_stack([a.joints[:, :2], np.r_[0.0, np.ones(len(SK.joints) - 1)]]),
                      a.support)
    out = placed_blend([hidden, b], box, [0.2, 0.2], 2, 0.05)
    np.testing.assert_allclose(out[0, :2], pb[0, :2])
    np.testing.assert_allclose(out[1, :2], (pa[1, :2] + pb[1, :2]) / 2)
    assert out[0, 2] == 0  # the nearest's visibility
    with pytest.raises(ValueError, match="finite"):
        placed_blend([a], box, [np.inf], 2, 0.05)


def _nothing_agrees(lib: Library, box, n: int) -> tuple[FrameResults, np.ndarray]:
    """Results of n frames where no key frame of ``lib`` agrees (own cost 1: no agreeing
    pairs; every joint transferred to (0, 0)), and the frames' regions, all ``box``."""
    n_j = len(lib.skeleton.joints)
    moved = np.zeros((n, len(lib.keyframes), n_j, 4))
    moved[:, :, :, 2:] = 1.0
    k = len(lib.keyframes)
    results = FrameResults(np.ones((n, k)), np.ones((n, k)), moved, np.full((n, 2), 100))
    return results, np.array([box] * n, np.float64)


def test_build_track_blends_exemplars_where_the_nearest_is_not_own():
    """Where nothing agrees and the region looks like two key frames alike, the placed
    skeleton is their mean; where the nearest is a key frame of this video, it alone."""
    a, b = _keyframe("a", (0, 0, 64, 100), seed=1), _keyframe("b", (0, 0, 64, 100), seed=2)
    lib = Library(SK, (a, b))
    n = 2
    results, boxes = _nothing_agrees(lib, a.box, n)
    look = np.array([[0.20, 0.20 + PLACE_TAU * 50], [0.20, 0.20]])  # frame 1: alike
    t = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes, appearance=look)
    np.testing.assert_allclose(t.joints[0, :, :2], a.joints[:, :2], atol=1e-3)
    np.testing.assert_allclose(t.joints[1, :, :2], (a.joints[:, :2] + b.joints[:, :2]) / 2,
                               atol=1e-3)
    nearest = np.array([[0.20, 0.20 + PLACE_TAU * 50], [0.20, 0.21]])  # frame 1: a nearer
    own = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes, appearance=nearest,
                      keyframe_frames={5: (a,)})
    np.testing.assert_allclose(own.joints[1, :, :2], a.joints[:, :2], atol=1e-3)
    # b nearer: b is another video's, so the blend (a counts, an own key frame or not)
    other = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes,
                        appearance=nearest[:, ::-1], keyframe_frames={5: (a,)})
    w = np.exp(-0.01 / PLACE_TAU)
    want = (b.joints[:, :2] + w * a.joints[:, :2]) / (1 + w)
    np.testing.assert_allclose(other.joints[1, :, :2], want, atol=1e-3)


def test_grow_windows_takes_the_person_a_part_belongs_to():
    legs = np.array([[100.0, 200, 160, 320]])
    person = np.array([[80.0, 60, 200, 330]])  # holds the legs, 2.25 x as tall
    np.testing.assert_allclose(grow_windows(legs, person), person)
    # too tall, not holding it, or barely taller: unchanged
    for other in ([[0.0, 0, 400, 600]], [[300.0, 60, 420, 330]], [[95.0, 190, 165, 330]]):
        np.testing.assert_allclose(grow_windows(legs, np.array(other)), legs)
    np.testing.assert_allclose(grow_windows(legs, np.zeros((0, 4))), legs)
    # of two that hold it, the taller
    two = np.vstack([person, [[90.0, 100, 180, 325]]])
    np.testing.assert_allclose(grow_windows(legs, two), person)


def _figure(pose: int, size=(200, 300)) -> np.ndarray:
    """A grey image with a stick figure whose arms are down (0) or up (1)."""
    img = np.full((size[1], size[0], 3), 90, np.uint8)
    cv2.circle(img, (100, 60), 18, (230, 230, 230), -1)
    cv2.line(img, (100, 80), (100, 190), (230, 230, 230), 12)
    cv2.line(img, (100, 190), (70, 280), (230, 230, 230), 10)
    cv2.line(img, (100, 190), (130, 280), (230, 230, 230), 10)
    ends = [((60, 170), (140, 170)), ((55, 30), (145, 30))][pose]
    for end in ends:
        cv2.line(img, (100, 95), end, (230, 230, 230), 9)
    return img


def test_appearance_chooses_the_key_frame_the_region_looks_like():
    box = (20.0, 10.0, 180.0, 295.0)
    keys = tuple(_keyframe(f"pose{p}", box, region_crop(_figure(p), box), seed=p)
                 for p in (0, 1))
    lib = Library(SK, keys)
    d = descriptor(keys[0].crop)
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-5)
    # the same figures bigger and elsewhere: the region scales them to one window
    frames = [cv2.resize(_figure(p), (400, 600)) for p in (1, 0, 1)]
    boxes = np.array([[40.0, 20, 360, 590]] * 3)
    look = appearance_distances(frames, boxes, lib)
    assert look.shape == (3, 2)
    np.testing.assert_array_equal(look.argmin(axis=1), [1, 0, 1])
    assert look.min() >= -1e-6 and look.min(axis=1).max() < LOOK_FIT
    with pytest.raises(ValueError, match="2 frames for 3 regions"):
        appearance_distances(frames[:2], boxes, lib)
    no_crop = Library(SK, (keys[0], _keyframe("bare", box)))
    assert np.isinf(appearance_distances(frames, boxes, no_crop)[:, 1]).all()
    # no agreeing pairs (own cost 1): the look decides; full agreement: the score does
    n = 3
    results = FrameResults(np.tile([[1.0, 2.0]], (n, 1)), np.ones((n, 2)),
                           np.zeros((n, 2, len(SK.joints), 4)), np.full((n, 2), 100))
    np.testing.assert_array_equal(choose_keyframes(results, lib, False, appearance=look)
                                  ["whole"], [1, 0, 1])
    agreeing = FrameResults(results.distances, np.full((n, 2), 0.5), results.joints,
                            results.n_edges)
    np.testing.assert_array_equal(choose_keyframes(agreeing, lib, False, appearance=look)
                                  ["whole"], [0, 0, 0])
    np.testing.assert_array_equal(choose_keyframes(results, lib, False)["whole"], [0, 0, 0])


def test_build_track_places_the_key_frame_where_nothing_agrees():
    k = _keyframe("a", (0, 0, 64, 100), n_edges=100)
    lib = Library(SK, (k,))
    n, n_j = 3, len(SK.joints)
    moved = np.zeros((n, 1, n_j, 4))
    moved[:, 0, :, :2] = k.joints[:, :2] + 2.0  # the transfer: a small move
    moved[:, 0, :, 2:] = 1.0
    moved[2, 0, :, :2] = k.joints[:, :2] + 60.0  # frame 2: the torso far off the person
    own = np.array([[1.0], [1 - 2 * FIT_PAIRS / 100], [1 - 2 * FIT_PAIRS / 100]])
    results = FrameResults(np.ones((n, 1)), own, moved, np.full((n, 2), 100))
    boxes = np.array([k.box] * n, np.float64)
    t = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes)
    np.testing.assert_allclose(t.joints[0, :, :2], k.joints[:, :2], atol=1e-4)  # placed
    np.testing.assert_allclose(t.joints[1, :, :2], k.joints[:, :2] + 2, atol=1e-4)  # moved
    np.testing.assert_allclose(t.joints[2, :, :2], k.joints[:, :2], atol=1e-4)  # rejected
    assert (t.provenance == PROVENANCE.index("matched")).all()
    plain = build_track(results, lib, fps=25, video="v.mp4")
    np.testing.assert_allclose(plain.joints[0, :, :2], k.joints[:, :2] + 2, atol=1e-4)


def test_look_fit_and_the_fit_with_appearance():
    look = np.array([[0.1, 0.5], [LOOK_FIT, 0.9], [LOOK_ZERO, 0.5], [0.9, np.inf],
                     [(LOOK_FIT + LOOK_ZERO) / 2, 1.0]])
    np.testing.assert_allclose(look_fit(look), [1, 1, 0, 0, 0.5])
    k = _keyframe("a", (0, 0, 64, 100))
    lib = Library(SK, (k, _keyframe("b", (0, 0, 64, 100), seed=1)))
    own = np.ones((5, 2))  # no agreeing pairs anywhere
    edges = np.full((5, 2), 100)
    assert library_fit(own, edges, lib).verdict == "does not fit"
    fit = library_fit(own, edges, lib, look)
    np.testing.assert_allclose(fit.per_frame, [1, 1, 0, 0, 0.5])
    # by look alone on 40 % of the frames: in part, and said so
    assert fit.share == pytest.approx(0.4) and fit.verdict == "fits in part"
    assert fit.agreeing == 0 and "by look only" in fit.message()
    # ... on 60 %: fits, by look, and said so
    most = look.copy()
    most[2:4] = look[0]
    by_look = library_fit(own, edges, lib, most)
    assert by_look.share == pytest.approx(0.8) and by_look.verdict == "fits"
    assert "by look" in by_look.message() and "check a few frames" in by_look.message()
    # by look on fewer frames than a fit needs (one in five): does not fit
    few = np.vstack([look[:1], np.full((4, 2), 0.9)])
    thin = library_fit(own, edges, lib, few)
    assert thin.share == pytest.approx(0.2) and thin.verdict == "does not fit"
    # agreeing pairs on that share still say "in part"
    agree = own.copy()
    agree[0] = 1.0 - 2 * FIT_PAIRS / 100  # frame 0: 2 x FIT_PAIRS agreeing of 100 pairs
    assert library_fit(agree, edges, lib, few).verdict == "fits in part"
    # a person the finder rarely found: the look is not counted, the frames fit by agreeing
    # pairs alone, and the message says why
    rare = library_fit(own, edges, lib, most, found=FOUND_SHARE - 0.01)
    assert rare.verdict == "does not fit" and rare.share == 0 and rare.look_ignored
    np.testing.assert_allclose(rare.per_frame, 0)
    assert "found on only 24%" in rare.message() and "mark one or two" in rare.message()
    assert library_fit(agree, edges, lib, most, found=0.0).verdict == "fits in part"
    often = library_fit(own, edges, lib, most, found=FOUND_SHARE)
    assert often.verdict == "fits" and not often.look_ignored
    assert library_fit(own, edges, lib, most, found=None).verdict == "fits"


@pytest.mark.slow
@pytest.mark.shared_data
def test_another_golfers_library_tracks_a_golfer(shared_data, tmp_path):
    """Golfer 2's 4 phase key frames on golfer 1 (a woman, smaller in the frame, bent over
    the ball: the detector's window sits on her legs and is grown to her; the regions are
    then fitted to the key frames' look, x1.1): upper-body PCK@0.2 0.96 measured (0.79
    without the fit, 0.09 before the placement), a fit by look (64 % of the frames), said
    so; the tennis sample's library on the same swing (another action) does not fit."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from cross_person import golf_library

    from kfstudio.analysis import analyse, track
    from kfstudio.evaluation.cases import SAMPLE
    from kfstudio.io.library import read_library
    from kfstudio.io.shared import read_golf_swing
    from kfstudio.track.metrics import pck

    target = read_golf_swing(1)
    lib = golf_library(2, tmp_path)
    a = analyse(target.video, lib, workers=2, cache_dir=str(tmp_path / "cache"))
    t = track(a, lib, workers=2)
    truth = target.truth
    assert pck(t.joints, truth.joints, truth.boxes, 0.2, lib.skeleton.upper) > 0.9
    assert a.regions.fitted is not None and a.regions.fitted[0] > 1.05
    assert t.meta["region_fit"] == pytest.approx(list(a.regions.fitted), abs=1e-4)
    assert t.meta["fit"]["verdict"] == "fits" and "by look" in t.meta["fit"]["message"]
    # the blended exemplars' disagreement widens those joints' spreads in the fusion
    from kfstudio.track.temporal import confidence_spread

    given = t.fusion_input
    base = confidence_spread(given.joints, given.config)
    assert given.spread is not None and given.spread.shape == base.shape
    assert np.all(given.spread >= base - 1e-9) and (given.spread > base + 1e-9).mean() > 0.5
    tennis = read_library(SAMPLE / "library.kfl")
    a = analyse(target.video, tennis, workers=2, cache_dir=str(tmp_path / "cache"))
    assert track(a, tennis, workers=2).meta["fit"]["verdict"] == "does not fit"


def test_detect_keeps_a_start_only_where_the_frame_looks_like_its_key_frame():
    """Two strokes that the matcher finds equally (every frame agrees); at the second the
    region looks like another phase (by more than LOOK_MARGIN): only the first stands."""
    from dataclasses import replace

    from kfstudio.analysis import Analysis
    from kfstudio.detection import LOOK_MARGIN, detect
    from kfstudio.track.region import Regions

    box = (0.0, 0.0, 64.0, 100.0)
    keys = tuple(replace(_keyframe(f"k{i}", box, seed=i), half="upper", frame=10 * i)
                 for i in range(3))
    lib = Library(SK, keys)
    n = 300
    rng = np.random.default_rng(2)
    own = 0.5 + 0.02 * rng.standard_normal((n, 3))  # 50 agreeing pairs: every frame fits
    for start in (60, 200):
        for i in range(3):
            own[start + 10 * i - 1:start + 10 * i + 2, i] -= 0.3
    results = FrameResults(own, own, np.zeros((n, 3, len(SK.joints), 4)), np.full((n, 2), 100))
    regions = Regions(np.zeros((n, 4)), np.zeros(n, np.uint8), np.ones(n))
    look = np.full((n, 3), 0.2)
    look[:, 0] = 0.2 + 2 * LOOK_MARGIN  # most frames look like another phase ...
    look[55:66, 0] = 0.1  # ... the first stroke's start like its first key frame
    a = Analysis("v.mp4", 25.0, (480, 360), np.zeros((n, 4)), None, results, (), regions,
                 appearance=look)

    def near(frames, want):
        return len(frames) == len(want) and all(abs(f - w) <= 2 for f, w in zip(
            sorted(frames), want, strict=True))

    out = detect(a, lib, "k0")
    assert near([d["frame"] for d in out["detections"]], [60])
    second = [d for d in out["rejected"] if abs(d["frame"] - 200) <= 2]
    assert second and not second[0]["looks_like"] and second[0]["fit"] == 1.0
    look[195:206, 0] = 0.2 + LOOK_MARGIN / 2  # nearly as alike as the nearest: kept
    assert near([d["frame"] for d in detect(a, lib, "k0")["detections"]], [60, 200])
    unmeasured = replace(a, appearance=None)  # no look: the matcher's minima all stand
    assert len(detect(unmeasured, lib, "k0")["detections"]) > 2


def test_no_place_reaches_track_and_batch(monkeypatch, tmp_path):
    """``--no-place`` is parsed for track and batch, and batch hands it to every video."""
    from kfstudio import batch
    from kfstudio.cli import build_parser

    args = build_parser().parse_args(["track", "v.mp4", "--library", "l.kfl", "--no-place",
                                      "--out", "t.kft"])
    assert args.no_place
    from kfstudio.cli_pipeline import _region

    assert _region(args).refit  # the regions' fit is on unless switched off
    assert not _region(build_parser().parse_args(
        ["batch", "f", "--library", "l.kfl", "--out", "o", "--no-region-fit"])).refit
    assert not build_parser().parse_args(["batch", "f", "--library", "l.kfl",
                                          "--out", "o"]).no_place
    seen = []
    monkeypatch.setattr(batch, "track_one", lambda *a, **k: seen.append(a[-1]) or a[2])
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "a.mp4").write_bytes(b"x")
    batch.run_batch(tmp_path / "in", "l.kfl", tmp_path / "out", None, place=False)
    assert seen == [False]


def _torso_keyframe(name: str, seed: int, crop: bool = True, width: float = 24.0) -> Keyframe:
    """A key frame with a torso of the given shoulder width (40 px tall) and random limbs."""
    k = _keyframe(name, (0, 0, 64, 100), seed=seed,
                  crop=np.full((100, 64, 3), 120, np.uint8) if crop else None)
    joints = k.joints.copy()
    for joint, xy in (("neck", (32, 28)), ("head", (32, 12)),
                      ("r_shoulder", (32 - width / 2, 30)), ("l_shoulder", (32 + width / 2, 30)),
                      ("r_hip", (24, 70)), ("l_hip", (40, 70))):
        joints[SK.index(joint), :2] = xy
    return Keyframe(k.name, k.half, k.source, k.frame, k.box, k.edges, joints, k.support,
                    crop=k.crop)


def test_on_body_moves_the_placed_skeleton_onto_the_body_quadrangle():
    k = _torso_keyframe("a", 1)
    put = placed(k, (10, 20, 74, 120))
    corners = put[[SK.index(n) for n in BODY_CORNERS], :2]
    out = on_body(put, corners + (5.0, -3.0), SK)
    np.testing.assert_allclose(out[:, :2], put[:, :2] + (5.0, -3.0))
    np.testing.assert_array_equal(out[:, 2], put[:, 2])
    # not found (NaN): as it was
    np.testing.assert_allclose(on_body(put, np.full((4, 2), np.nan), SK), put)
    # a corner the skeleton does not show does not count
    hidden = put.copy()
    hidden[SK.index("l_hip"), 2] = 0
    quad = corners + (5.0, -3.0)
    quad[2] += (40.0, 40.0)  # the hidden corner's own offset is ignored
    np.testing.assert_allclose(on_body(hidden, quad, SK)[:, :2], put[:, :2] + (5.0, -3.0))
    # a quadrangle whose centre lies in the frame's region moves it; one outside the region
    # (the head/body tracker left the person) does not
    box = (10, 20, 74, 120)
    np.testing.assert_allclose(on_body(put, corners + (5.0, -3.0), SK, box)[:, :2],
                               put[:, :2] + (5.0, -3.0))
    away = corners + (80.0, -60.0)
    assert not (box[0] <= away[:, 0].mean() <= box[2])
    np.testing.assert_allclose(on_body(put, away, SK, box), put)


def test_build_track_puts_blended_skeletons_on_the_tracked_body():
    """Where the skeleton is placed from other videos' key frames, it follows the tracked body
    quadrangle; not where the nearest key frame is this video's own, and not when the
    reference's body quadrangle is a strip (MIN_BODY_ASPECT)."""
    a, b = _torso_keyframe("a", 1), _torso_keyframe("b", 2)
    lib = Library(SK, (a, b))
    n = 2
    results, boxes = _nothing_agrees(lib, a.box, n)
    look = np.array([[0.20, 0.20], [0.20, 0.20]])
    plain = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes, appearance=look)
    corners = [SK.index(c) for c in BODY_CORNERS]
    quads = np.full((n, 2, 4, 2), np.nan)
    quads[0, 1] = plain.joints[0, corners, :2] + np.array([6.0, 4.0])  # frame 1: not found
    t = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes, appearance=look,
                    quads=quads)
    np.testing.assert_allclose(t.joints[0, :, :2], plain.joints[0, :, :2] + (6.0, 4.0),
                               atol=1e-3)
    np.testing.assert_allclose(t.joints[1], plain.joints[1])
    own = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes,
                      appearance=np.array([[0.20, 0.30]] * n), quads=quads,
                      keyframe_frames={5: (a,)})
    np.testing.assert_allclose(own.joints[0, :, :2], a.joints[:, :2], atol=1e-3)
    strip = Library(SK, (_torso_keyframe("a", 1, width=4.0), _torso_keyframe("b", 2, width=4.0)))
    assert body_aspect(strip) < MIN_BODY_ASPECT <= body_aspect(lib)
    narrow = build_track(results, strip, fps=25, video="v.mp4", boxes=boxes, appearance=look,
                         quads=quads)
    flat = build_track(results, strip, fps=25, video="v.mp4", boxes=boxes, appearance=look)
    np.testing.assert_allclose(narrow.joints, flat.joints)


def test_placed_blend_spread_is_the_exemplars_weighted_distance_from_their_mean():
    a, b, c = (_keyframe(n, (0, 0, 64, 100), seed=s) for n, s in (("a", 1), ("b", 2), ("c", 3)))
    box = (10, 20, 42, 70)
    d = np.array([0.20, 0.23, 0.26])
    joints, spread = placed_blend_spread([a, b, c], box, d, 8, 0.05)
    np.testing.assert_allclose(joints, placed_blend([a, b, c], box, d, 8, 0.05))
    each = [placed(k, box) for k in (a, b, c)]
    w = np.exp(-(d - d.min()) / 0.05)
    for j in range(len(SK.joints)):  # a plain loop
        mean = sum(wi * p[j, :2] for wi, p in zip(w, each, strict=True)) / w.sum()
        sq = sum(wi * np.sum((p[j, :2] - mean) ** 2) for wi, p in zip(w, each, strict=True))
        assert spread[j] == pytest.approx(np.sqrt(sq / w.sum()))
    # the nearest alone, or a joint only one shows: no spread; shown by none: NaN
    assert np.all(placed_blend_spread([a, b, c], box, d, 1, 0.05)[1] == 0)
    hide = np.column_stack([a.joints[:, :2], np.r_[0.0, 0.0, np.ones(len(SK.joints) - 2)]])
    only_b = Keyframe(a.name, a.half, a.source, a.frame, a.box, a.edges, hide, a.support)
    hide_b = np.column_stack([b.joints[:, :2], np.r_[0.0, 1.0, np.ones(len(SK.joints) - 2)]])
    other = Keyframe(b.name, b.half, b.source, b.frame, b.box, b.edges, hide_b, b.support)
    _, sp = placed_blend_spread([only_b, other], box, [0.2, 0.2], 2, 0.05)
    assert np.isnan(sp[0]) and sp[1] == 0 and np.all(sp[2:] > 0)


def test_build_track_keeps_the_blended_exemplars_spread():
    a, b = _keyframe("a", (0, 0, 64, 100), seed=1), _keyframe("b", (0, 0, 64, 100), seed=2)
    lib = Library(SK, (a, b))
    n = 2
    results, boxes = _nothing_agrees(lib, a.box, n)
    look = np.array([[0.20, 0.20], [0.20, 0.20]])
    t = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes, appearance=look)
    half = np.linalg.norm(a.joints[:, :2] - b.joints[:, :2], axis=1) / 2  # two alike: d / 2
    np.testing.assert_allclose(t.placed_spread[0], half / 100, rtol=1e-5)
    # where the nearest is the video's own key frame, nothing is blended: no spread
    own = build_track(results, lib, fps=25, video="v.mp4", boxes=boxes,
                      appearance=np.array([[0.20, 0.30]] * n), keyframe_frames={5: (a,)})
    assert own.placed_spread is None
