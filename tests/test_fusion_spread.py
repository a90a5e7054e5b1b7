"""The fusion's observation spreads: several observation sets in the smoother, the anchored
motion tracks, the matched joints' evidence and the fit of a log-variance model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kfstudio.model import PROVENANCE, EdgeSet, Keyframe, Library, Skeleton
from kfstudio.track import anchored
from kfstudio.track.anchored import (
    AnchoredTrack,
    Interpolation,
    anchored_tracks,
    interpolated,
    interpolation_features,
    interpolation_spread,
    track_spread,
)
from kfstudio.track.fusion import (
    combined,
    robust_smooth,
    robust_smooth_many,
    smooth,
    smooth_reference_many,
)
from kfstudio.track.spread import fit_log_variance, matched_features, matched_spread
from kfstudio.track.temporal import FusionConfig, fuse_joints


@pytest.mark.parametrize("seed", range(4))
def test_several_observation_sets_smooth_as_separate_terms(seed):
    rng = np.random.default_rng(seed)
    n, d = int(rng.integers(3, 30)), 2
    ys = [rng.normal(0, 10, (n, d)) for _ in range(3)]
    rs = [rng.uniform(0.2, 4, (n, d)) for _ in range(3)]
    for r in rs:
        r[rng.random((n, d)) < 0.4] = np.inf
    rs[0][0] = 1.0
    u, q = rng.normal(0, 2, (n - 1, d)), rng.uniform(0.05, 2, (n - 1, d))
    m, _ = smooth(*combined(ys, rs), u, q)
    np.testing.assert_allclose(m, smooth_reference_many(ys, rs, u, q)[0], rtol=1e-6,
                               atol=1e-6)
    # no reweighting: the same as the plain smoother of the combined observations
    m0, _, w = robust_smooth_many(ys, rs, u, q, iterations=0)
    np.testing.assert_allclose(m0, m)
    assert all((wi == 1).all() for wi in w)


def test_one_set_is_the_robust_smoother_of_before_and_the_unsupported_set_loses():
    n = 31
    truth = np.cumsum(np.r_[0.0, np.full(n - 1, 2.0)])[:, None]
    u, q = np.full((n - 1, 1), 2.0), np.full((n - 1, 1), 0.05)
    rng = np.random.default_rng(1)
    good = truth + rng.normal(0, 0.3, (n, 1))
    bad = truth.copy()
    bad[12:18] += 25.0  # a stretch where one observer is wrong
    r = np.full((n, 1), 0.5)
    m1, _, w1 = robust_smooth(good, r, u, q)
    m2, _, w2 = robust_smooth_many([good], [r], u, q)
    np.testing.assert_array_equal(m1, m2)
    np.testing.assert_array_equal(w1, w2[0])
    m, _, (wg, wb) = robust_smooth_many([good, bad], [r, r], u, q)
    assert np.abs(m - truth).max() < 2.0
    assert wb[12:18].max() < 0.1 < wg[12:18].min()
    plain, _ = smooth(*combined([good, bad], [r, r]), u, q)
    assert np.abs(plain - truth).max() > 8.0  # without reweighting it is pulled halfway


def test_robust_smoother_refuses_mismatched_sets():
    y, r = np.zeros((4, 2)), np.ones((4, 2))
    u, q = np.zeros((3, 2)), np.ones((3, 2))
    with pytest.raises(ValueError, match="one variance array"):
        robust_smooth_many([y, y], [r], u, q)
    with pytest.raises(ValueError, match="groups"):
        robust_smooth_many([np.zeros((4, 3))], [np.ones((4, 3))], np.zeros((3, 3)),
                           np.ones((3, 3)), groups=2)


# -- the anchored motion tracks ---------------------------------------------------------------
def _texture(rng, size):
    return cv2.GaussianBlur(rng.integers(0, 255, size).astype(np.uint8), (5, 5), 1.5)


def _sliding(n=30, step=(2.0, 1.0)):
    """A textured image translated by ``step`` px a frame, and a point on it per frame."""
    rng = np.random.default_rng(4)
    big = _texture(rng, (400, 500))
    frames, points = [], []
    for t in range(n):
        m = np.float32([[1, 0, step[0] * t], [0, 1, step[1] * t]])
        frames.append(cv2.warpAffine(big, m, (500, 400), borderMode=cv2.BORDER_REFLECT))
        points.append((200 + step[0] * t, 150 + step[1] * t))
    return frames, np.array(points)


def _ranged(frames, log=None):
    def frame_range(a, b):
        if log is not None:
            log.append((a, b))
        return iter(frames[a:b])
    return frame_range


def test_anchored_tracks_follow_the_motion_both_ways_and_count_gap_and_path(monkeypatch):
    monkeypatch.setattr(anchored, "BLOCK", 7)  # several blocks, the last one short
    frames, truth = _sliding(30)
    n = len(frames)
    anchors = np.zeros((n, 2), bool)
    anchors[5, 0] = anchors[24, 0] = True  # joint 0 anchored twice, joint 1 never
    positions = np.zeros((n, 2, 2))
    positions[:, 0] = truth
    log = []
    fwd, bwd = anchored_tracks(_ranged(frames, log), anchors, positions, np.full(n, 100.0),
                               FusionConfig())
    assert log[0] == (0, n) and log[1] == (23, 30) and log[-1] == (0, 2)
    assert np.isnan(fwd.points[:5, 0]).all() and np.isnan(bwd.points[25:, 0]).all()
    assert np.isnan(fwd.points[:, 1]).all() and np.isinf(bwd.gap[:, 1]).all()
    np.testing.assert_allclose(fwd.points[5:, 0], truth[5:], atol=0.3)
    np.testing.assert_allclose(bwd.points[:25, 0], truth[:25], atol=0.3)
    assert fwd.gap[5, 0] == 0 and fwd.gap[23, 0] == 18 and fwd.gap[24, 0] == 0
    assert bwd.gap[0, 0] == 5 and bwd.gap[20, 0] == 4
    np.testing.assert_allclose(fwd.path[15, 0], 10 * np.hypot(2, 1) / 100, rtol=0.03)


def test_a_track_that_loses_its_point_ends_until_the_next_anchor():
    frames, truth = _sliding(12)
    flat = np.full_like(frames[0], 120)
    frames = frames[:6] + [flat] * 6  # the texture is gone from frame 6 on
    n = len(frames)
    anchors = np.zeros((n, 1), bool)
    anchors[0] = True
    positions = np.zeros((n, 1, 2))
    positions[:, 0] = truth
    fwd, bwd = anchored_tracks(_ranged(frames), anchors, positions, np.full(n, 100.0),
                               FusionConfig())
    assert np.isfinite(fwd.points[:6, 0]).all() and np.isnan(fwd.points[6:, 0]).all()
    assert np.isnan(bwd.points[1:, 0]).all() and np.isfinite(bwd.points[0, 0]).all()


def test_track_spread_grows_with_path_and_is_infinite_without_a_track():
    gap = np.array([[0.0], [5.0], [np.inf]])
    path = np.array([[0.0], [0.5], [np.inf]])
    t = AnchoredTrack(np.zeros((3, 1, 2)), gap, path)
    s = track_spread(t, (-8.0, 1.0, 0.5))
    assert s[0, 0] == pytest.approx(np.exp(-4.0))
    assert s[1, 0] == pytest.approx(np.exp(0.5 * (-8 + np.log1p(5) + 0.5 * np.log1p(5))))
    assert np.isinf(s[2, 0])


def test_fusion_follows_the_anchored_track_where_the_matcher_is_off_for_a_stretch():
    frames, truth = _sliding(30)
    n = len(frames)
    joints = np.zeros((n, 1, 4))
    joints[:, 0, :2] = truth + np.random.default_rng(2).normal(0, 0.5, (n, 2))
    joints[:, 0, 2] = joints[:, 0, 3] = 1
    joints[6:24, 0, :2] += [30.0, 0.0]  # the matcher on the wrong arm for 18 frames
    prov = np.full((n, 1), PROVENANCE.index("matched"), np.uint8)
    prov[[0, -1]] = PROVENANCE.index("keyframe")
    joints[[0, -1], 0, :2] = truth[[0, -1]]
    boxes = np.tile([100.0, 50.0, 300.0, 250.0], (n, 1))
    spread = np.full((n, 1), 0.05)
    with_tracks, _ = fuse_joints(lambda: iter(frames), joints, prov, boxes, FusionConfig(
        track_coefficients=(-9.0, 0.5, 0.5)), spread=spread, frame_range=_ranged(frames))
    alone, _ = fuse_joints(lambda: iter(frames), joints, prov, boxes, FusionConfig(
        track_coefficients=None, interp_coefficients=None), spread=spread)
    err = lambda out: np.hypot(*(out[6:24, 0, :2] - truth[6:24]).T).max()  # noqa: E731
    assert err(with_tracks) < 2.0 < 4.0 < err(alone)
    # without frame_range the blocks are taken from ``frames``: the same result
    again, _ = fuse_joints(lambda: iter(frames), joints, prov, boxes, FusionConfig(
        track_coefficients=(-9.0, 0.5, 0.5)), spread=spread)
    np.testing.assert_allclose(again, with_tracks)
    with pytest.raises(ValueError, match="spread"):
        fuse_joints(lambda: iter(frames), joints, prov, boxes, spread=np.ones((n, 2)))


# -- the line between two anchors -------------------------------------------------------------
def _interpolated_reference(anchors, positions, heights, reach):
    """``interpolated`` frame by frame and joint by joint (its check)."""
    n, n_j = anchors.shape
    pts = np.full((n, n_j, 2), np.nan)
    near, trav, bend = (np.full((n, n_j), np.nan) for _ in range(3))
    for j in range(n_j):
        for t in range(n):
            before = [a for a in range(t) if anchors[a, j]]
            after = [b for b in range(t + 1, n) if anchors[b, j]]
            if anchors[t, j] or not before or not after:
                continue
            a, b = before[-1], after[0]
            if b - a > reach:
                continue
            p = positions[:, j]
            w = (t - a) / (b - a)
            pts[t, j] = (1 - w) * p[a] + w * p[b]
            near[t, j] = (t - a) * (b - t) / (b - a)
            h = max(heights[t], 1.0)
            trav[t, j] = np.hypot(*(p[b] - p[a])) / h
            v = (p[b] - p[a]) / (b - a)
            accs = [0.0]
            if len(before) > 1:
                a0 = before[-2]
                accs.append(np.linalg.norm(v - (p[a] - p[a0]) / (a - a0)) / ((b - a0) / 2))
            if len(after) > 1:
                b1 = after[1]
                accs.append(np.linalg.norm((p[b1] - p[b]) / (b1 - b) - v) / ((b1 - a) / 2))
            bend[t, j] = 0.5 * max(accs) * (t - a) * (b - t) / h
    return pts, near, trav, bend


@pytest.mark.parametrize("seed", range(4))
def test_interpolation_between_anchors_matches_its_reference(seed):
    rng = np.random.default_rng(seed)
    n, n_j = 40, 3
    anchors = rng.random((n, n_j)) < 0.2
    positions = rng.normal(200, 50, (n, n_j, 2))
    heights = rng.uniform(50, 200, n)
    line = interpolated(anchors, positions, heights, reach=8)
    ref = _interpolated_reference(anchors, positions, heights, 8)
    got_all = (line.points, line.nearness, line.travel, line.bend)
    for got, want in zip(got_all, ref, strict=True):
        np.testing.assert_allclose(got, want, equal_nan=True)


def test_interpolation_is_the_line_within_reach_and_nothing_elsewhere():
    n = 20
    anchors = np.zeros((n, 1), bool)
    anchors[[2, 6, 18], 0] = True
    positions = np.zeros((n, 1, 2))
    positions[2, 0], positions[6, 0], positions[18, 0] = (0, 0), (40, 20), (0, 0)
    line = interpolated(anchors, positions, np.full(n, 100.0), reach=10)
    np.testing.assert_allclose(line.points[3:6, 0], [[10, 5], [20, 10], [30, 15]])
    np.testing.assert_allclose(line.nearness[3:6, 0], [0.75, 1.0, 0.75])
    np.testing.assert_allclose(line.travel[3:6, 0], np.hypot(40, 20) / 100)
    # before the first anchor, on anchors, and in the gap of 12 frames (> reach): no line
    assert np.isnan(line.points[[0, 1, 2, 6, 7, 12, 17, 19], 0]).all()
    # the velocity changes at anchor 6 (to the line 6 -> 18, out of reach but an anchor):
    # (0, 0) - (40, 20) in 4 frames, then back in 12: 1/2 acc (t - a)(b - t) off the line
    acc = np.hypot(*(np.array([-40.0, -20.0]) / 12 - np.array([40.0, 20.0]) / 4)) / (16 / 2)
    np.testing.assert_allclose(line.bend[3:6, 0], 0.5 * acc * np.array([3, 4, 3]) / 100)
    c = (-10.0, 1.0, 2.0, 1.5)
    s = interpolation_spread(line, c)
    assert np.isinf(s[[0, 2, 10], 0]).all()
    assert s[4, 0] > s[3, 0]  # further from the anchors: wider
    f = interpolation_features(line)
    assert np.isnan(f[0, 0]).all() and f[4, 0, 0] == 1.0
    for i in (2, 3):  # the joint went further, or turned more: wider
        more = [line.nearness, line.travel, line.bend]
        more[i - 1] = 2 * more[i - 1]
        wider = interpolation_spread(Interpolation(line.points, *more), c)
        assert (wider[3:6, 0] > s[3:6, 0]).all()
    # a joint's only two anchors: no neighbour to see a turn by
    alone = interpolated(anchors & (np.arange(n) < 10)[:, None], positions, np.full(n, 100.0),
                         reach=10)
    np.testing.assert_allclose(alone.bend[3:6, 0], 0.0)
    with pytest.raises(ValueError, match="agree"):
        interpolated(anchors, positions[:5], np.full(n, 100.0), reach=10)


def test_fusion_follows_the_line_between_close_anchors_where_matcher_and_flow_fail():
    # a blank video (no flow holds: every step lost), anchors every 5 frames of a joint
    # moving in a straight line, the matcher 30 px off on the frames between
    n = 21
    frames = [np.full((120, 160, 3), 128, np.uint8) for _ in range(n)]
    truth = np.column_stack([40 + 3.0 * np.arange(n), 60 + 1.0 * np.arange(n)])
    joints = np.zeros((n, 1, 4))
    joints[:, 0, :2] = truth + [30.0, 0.0]
    joints[:, 0, 2] = joints[:, 0, 3] = 1
    prov = np.full((n, 1), PROVENANCE.index("matched"), np.uint8)
    at = np.arange(0, n, 5)
    prov[at] = PROVENANCE.index("keyframe")
    joints[at, 0, :2] = truth[at]
    boxes = np.tile([20.0, 10.0, 140.0, 110.0], (n, 1))
    spread = np.full((n, 1), 0.1)
    err = {}
    for label, cfg in (("line", FusionConfig()),
                       ("no line", FusionConfig(interp_coefficients=None))):
        out, _ = fuse_joints(lambda: iter(frames), joints, prov, boxes, cfg, spread=spread,
                             frame_range=_ranged(frames))
        err[label] = np.hypot(*(out[:, 0, :2] - truth).T).max()
    assert err["line"] < 3.0 < 15.0 < err["no line"]


# -- the matched joints' evidence -----------------------------------------------------------
def _library():
    sk = Skeleton.person()
    edges = EdgeSet(np.zeros((10, 2)), np.zeros(10))
    ks = []
    for i, half in enumerate(("upper", "upper", "upper", "lower")):
        ks.append(Keyframe(f"k{i}", half, "v.mp4", i, (0, 0, 100, 100), edges,
                           np.ones((14, 3)), tuple(np.zeros(0, np.int64) for _ in range(14))))
    return Library(sk, tuple(ks))


def test_matched_features_read_the_evidence_of_each_half():
    lib = _library()
    n, k, j = 4, 4, len(lib.skeleton.joints)
    dist = np.array([[1.0, 2.0, 3.0, 1.0], [5.0, 4.0, 9.0, 2.0], [3.0, 4.0, 3.0, np.inf],
                     [2.0, 1.0, 0.5, 1.0]])
    own = np.full((n, k), 0.5)
    n_edges = np.full((n, 2), 40)
    transferred = np.zeros((n, k, j, 4))
    transferred[:, 1, :, 0] = 10.0  # key frame 1 puts every joint 10 px to the right
    joints = np.zeros((n, j, 4))
    joints[:, :, 3] = 0.5
    chosen = np.array([[0, 3], [1, 3], [0, -1], [2, 3]])
    f = matched_features(dist, own, n_edges, transferred, lib, chosen, ("upper", "lower"),
                         joints, np.full(n, 100.0))
    up, low = list(lib.skeleton.upper), list(lib.skeleton.lower)
    assert f.shape == (n, j, 5) and (f[..., 0] == 1).all()
    np.testing.assert_allclose(f[..., 1], np.log(0.5))
    np.testing.assert_allclose(f[0, up, 2], np.log1p(0.5 * 10))  # half of 10 edge points
    # frame 0: upper chose 0, its nearest other is 1 (10 px apart, x 1/100 of the height)
    np.testing.assert_allclose(f[0, up, 3], np.log(0.02 + 0.1))
    np.testing.assert_allclose(f[2, up, 3], np.log(0.02 + 0.0))  # 0 and its nearest, 2, agree
    np.testing.assert_allclose(f[3, up, 3], np.log(0.02 + 0.1))  # 2 and its nearest, 1
    np.testing.assert_allclose(f[:, low, 3], np.log(0.02))  # one lower key frame only
    # the chosen key frame's distance against its own curve (2, 4, 4, 1): frame 1, key
    # frame 1: (4 - 1) / (median 3 - 1) = 1.5
    np.testing.assert_allclose(f[1, up, 4], 1.5)
    np.testing.assert_allclose(f[0, up, 4], 0.0)
    s = matched_spread(f, (-4.0, 0, 0, 0, 0))
    np.testing.assert_allclose(s, np.exp(-2.0))
    with pytest.raises(ValueError, match="coefficients"):
        matched_spread(f, (1.0, 2.0))


def test_fit_log_variance_recovers_the_model_it_was_drawn_from():
    rng = np.random.default_rng(0)
    m = 20000
    x = np.column_stack([np.ones(m), rng.normal(0, 1, m), rng.uniform(0, 2, m)])
    c = np.array([-5.0, 0.8, -0.6])
    sd = np.exp(0.5 * x @ c)
    # a 2-D Student-t (nu = 3) error of spread sd per coordinate
    g = rng.normal(0, 1, (m, 2)) * sd[:, None] / np.sqrt(rng.chisquare(3, m) / 3)[:, None]
    got = fit_log_variance(x, np.hypot(*g.T))
    np.testing.assert_allclose(got, c, atol=0.08)
    bounded = fit_log_variance(x, np.hypot(*g.T), rising=(2,))
    assert bounded[2] >= 0
    with pytest.raises(ValueError, match="features"):
        fit_log_variance(x[:, :2][:1], np.ones(1))


def test_tracks_within_reach_read_only_the_frames_near_anchors_and_match_the_full_ones():
    frames, truth = _sliding(40)
    n = len(frames)
    anchors = np.zeros((n, 1), bool)
    anchors[[3, 30]] = True
    positions = np.zeros((n, 1, 2))
    positions[:, 0] = truth
    log = []
    fwd, bwd = anchored_tracks(_ranged(frames, log), anchors, positions, np.full(n, 100.0),
                               FusionConfig(), reach=5)
    assert log == [(3, 9), (30, 36), (0, 4), (25, 31)]  # forwards, then backwards
    full = anchored_tracks(_ranged(frames), anchors, positions, np.full(n, 100.0),
                           FusionConfig())
    for near, whole in zip((fwd, bwd), full, strict=True):
        inside = np.isfinite(near.gap)
        assert (near.gap[inside] <= 5).all()
        np.testing.assert_array_equal(inside, whole.gap <= 5)
        np.testing.assert_allclose(near.points[inside], whole.points[inside])


def test_true_runs_are_the_runs_of_true():
    from kfstudio.track.anchored import true_runs

    assert true_runs([]) == []
    assert true_runs([False, False]) == []
    assert true_runs([True, True, False, True, False, False, True]) == [(0, 2), (3, 4), (6, 7)]
    assert true_runs(np.array([0, 1, 1, 1])) == [(1, 4)]
