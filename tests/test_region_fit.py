"""The regions of a video without own key frames brought to the library's key frames' look
(``track.region_fit``): the box arithmetic, the search on a drawn figure, and where the
analysis applies it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kfstudio.model import EdgeSet, Keyframe, Library, Skeleton
from kfstudio.track import region_fit
from kfstudio.track.appearance import region_crop
from kfstudio.track.region_fit import (
    IDENTITY,
    adjusted,
    best_correction,
    fit_correction,
    padded_crop,
)

SK = Skeleton.person()
TRUE_BOX = (100.0, 60.0, 260.0, 330.0)


def _figure() -> np.ndarray:
    """A 400x360 grey frame with a stick figure inside TRUE_BOX (arms up)."""
    img = np.full((400, 360, 3), 90, np.uint8)
    ink = (230, 230, 230)
    cv2.circle(img, (180, 110), 18, ink, -1)
    cv2.line(img, (180, 130), (180, 230), ink, 12)
    cv2.line(img, (180, 230), (150, 320), ink, 10)
    cv2.line(img, (180, 230), (210, 320), ink, 10)
    for end in ((135, 75), (225, 75)):
        cv2.line(img, (180, 145), end, ink, 9)
    return img


def _library(image) -> Library:
    joints = np.column_stack([np.full(len(SK.joints), 180.0), np.full(len(SK.joints), 200.0),
                              np.ones(len(SK.joints))])
    k = Keyframe("k", "upper", "v.mp4", 0, TRUE_BOX, EdgeSet(np.zeros((0, 2)), np.zeros(0)),
                 joints, tuple(np.zeros(0, np.int64) for _ in SK.joints),
                 crop=region_crop(image, TRUE_BOX))
    return Library(SK, (k,))


def test_adjusted_scales_about_the_centre_and_shifts_by_the_height():
    b = np.array([[10.0, 20.0, 30.0, 60.0]])
    np.testing.assert_allclose(adjusted(b, IDENTITY), b)
    np.testing.assert_allclose(adjusted(b, (2.0, 0.0, 0.0)), [[0.0, 0.0, 40.0, 80.0]])
    np.testing.assert_allclose(adjusted(b, (1.0, 0.25, -0.5)), [[-10.0, 30.0, 10.0, 70.0]])
    assert 1.0 in region_fit.SCALES and 0.0 in region_fit.SHIFTS_Y  # the identity is searched


def test_padded_crop_keeps_the_box_shape_past_the_border():
    img = np.full((50, 40, 3), 7, np.uint8)
    crop = padded_crop(img, (-10, -5, 30, 45))
    assert crop.shape == (50, 40, 3)
    assert (crop[:5] == 0).all() and (crop[:, :10] == 0).all() and (crop[5:, 10:] == 7).all()
    np.testing.assert_array_equal(padded_crop(img, (5, 5, 20, 30)), img[5:30, 5:20])


@pytest.mark.parametrize("s, dy", [(1.21, -0.075), (1.0, 0.0), (0.909, 0.075)])
def test_the_search_finds_the_box_the_key_frame_was_cut_with(s, dy):
    """A region too small (or large) and off by a shift, as the detector's conversion gives
    on another person: the search returns the correction that restores the key frame's."""
    image = _figure()
    lib = _library(image)
    true = np.array([TRUE_BOX])
    # the region whose correction (s, dy, 0) is the true box
    wrong = adjusted(true, (1 / s, 0.0, 0.0))
    wrong = wrong - np.array([[0, 1, 0, 1]]) * dy * (wrong[0, 3] - wrong[0, 1])
    np.testing.assert_allclose(adjusted(wrong, (s, dy, 0.0)), true, atol=1e-9)
    from kfstudio.track.appearance import keyframe_descriptors

    found = best_correction(image, wrong[0], keyframe_descriptors(lib))
    assert found[0] == pytest.approx(s, abs=0.02)
    assert found[1] == pytest.approx(dy, abs=0.01) and found[2] == 0.0
    boxes = np.repeat(wrong, 5, axis=0)
    ticks = []
    video_fit = fit_correction(lambda t: image, boxes, lib,
                               progress=lambda d, n: ticks.append((d, n)))
    np.testing.assert_allclose(video_fit, found)
    assert ticks[-1] == (5, 5)


def test_no_crop_no_correction():
    lib = _library(_figure())
    bare = Library(SK, (Keyframe("k", "upper", "v.mp4", 0, TRUE_BOX,
                                 EdgeSet(np.zeros((0, 2)), np.zeros(0)),
                                 lib.keyframes[0].joints, lib.keyframes[0].support),))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX]), bare) == IDENTITY


def test_frames_that_disagree_on_the_scale_keep_the_regions(monkeypatch):
    """Where the frames' best scales scatter (Pose2Sim's other cameras: quartiles 1.1 and
    1.6), the look says nothing about the conversion: no correction."""
    lib = _library(_figure())
    scales = iter([0.83, 1.0, 1.21, 1.46, 1.61, 1.0])
    monkeypatch.setattr(region_fit, "best_correction", lambda *a: (next(scales), 0.0, 0.0))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX] * 6), lib) == IDENTITY
    steady = iter([1.1, 1.21, 1.21, 1.21, 1.1, 1.21])
    monkeypatch.setattr(region_fit, "best_correction", lambda *a: (next(steady), -0.075, 0.0))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX] * 6), lib) == \
        pytest.approx((1.21, -0.075, 0.0))


def test_a_correction_that_only_shifts_the_region_is_not_applied(monkeypatch):
    """Golfer 3's library on golfer 1: every frame's best box the same size, shifted up and
    sideways (what the look aligns there is the library's framing): no correction."""
    lib = _library(_figure())
    monkeypatch.setattr(region_fit, "best_correction", lambda *a: (1.0, -0.075, 0.075))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX] * 6), lib) == IDENTITY


def test_frames_whose_best_look_is_at_the_search_edge_keep_the_regions(monkeypatch):
    """Pose2Sim's camera 3 with camera 1's library: half the frames' best scale is the
    largest searched, so the look's optimum lies beyond the search, or nowhere: no
    correction. Fewer than half at the edge still correct."""
    lib = _library(_figure())
    top = region_fit.SCALES[-1]
    edge = iter([region_fit.SCALES[-2]] * 3 + [top] * 3)
    monkeypatch.setattr(region_fit, "best_correction", lambda *a: (next(edge), 0.0, 0.0))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX] * 6), lib) == IDENTITY
    low = iter([region_fit.SCALES[0]] * 4 + [region_fit.SCALES[1]] * 2)
    monkeypatch.setattr(region_fit, "best_correction", lambda *a: (next(low), 0.0, 0.0))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX] * 6), lib) == IDENTITY
    inside = iter([region_fit.SCALES[-2]] * 4 + [top] * 2)
    monkeypatch.setattr(region_fit, "best_correction", lambda *a: (next(inside), 0.0, 0.0))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX] * 6), lib) == \
        pytest.approx((region_fit.SCALES[-2], 0.0, 0.0))


def test_frames_that_disagree_on_a_shift_keep_the_regions(monkeypatch):
    """A rendered Penn player: the frames agree on the scale but their best sideways shifts
    run from one edge of the search to the other: no correction. Shifts within one step
    still correct (the golf pairs')."""
    lib = _library(_figure())
    spread = iter([(1.1, -0.15, -0.075)] * 3 + [(1.1, -0.075, 0.075)] * 3)
    monkeypatch.setattr(region_fit, "best_correction", lambda *a: next(spread))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX] * 6), lib) == IDENTITY
    near = iter([(1.1, -0.075, 0.0)] * 3 + [(1.1, 0.0, 0.0)] * 3)
    monkeypatch.setattr(region_fit, "best_correction", lambda *a: next(near))
    assert fit_correction(lambda t: _figure(), np.array([TRUE_BOX] * 6), lib) == \
        pytest.approx((1.1, -0.0375, 0.0))
