"""Robust joint localisation: quadrangle tracker, pruning V, chain prior, learning."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kfstudio.io import open_video, read_truth
from kfstudio.io.library import read_library
from kfstudio.io.params import ParamsFormatError, read_params, write_params
from kfstudio.track.bodytrack import (
    _fitting,
    _segment_distances,
    allowed_pairs,
    prunable_sides,
    quadrangles,
    track_quadrangles,
)
from kfstudio.track.chain import refine_joints
from kfstudio.track.config import LocaliseConfig, check_level
from kfstudio.track.learn import fit_outlier_mixture, link_residuals, robust_sd
from kfstudio.track.localise import localise, templates_from_keyframes

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


@pytest.fixture(scope="module")
def sample():
    return read_library(SAMPLE / "library.kfl"), read_truth(SAMPLE / "truth.json")


def test_config_checks_its_values_and_round_trips(tmp_path):
    with pytest.raises(ValueError, match="rho must be in"):
        LocaliseConfig(rho=1.5)
    with pytest.raises(ValueError, match=r"particles must be an integer in 0\.\.100000"):
        LocaliseConfig(particles=-1)
    for bad in ({"gamma": float("nan")}, {"gamma": "0.1"}, {"draws": 2.5}, {"seed": True},
                {"body_walk": (0.1, float("inf"), 0.1)}, {"link_sigma": {"r_wrist": -1}}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            LocaliseConfig(**bad)
    with pytest.raises(ValueError, match="unknown localisation level"):
        check_level("magic")
    cfg = LocaliseConfig(gamma=0.05, link_sigma={"r_wrist": 0.3}, body_walk=(0.1, 0.2, 0.3))
    write_params(tmp_path / "p.json", cfg, {"from": "a test"})
    assert read_params(tmp_path / "p.json") == cfg
    (tmp_path / "bad.json").write_text(json.dumps({"format": "kfstudio-params",
                                                   "format_version": 1, "params": {"gama": 1}}))
    with pytest.raises(ParamsFormatError, match="unknown localisation parameters"):
        read_params(tmp_path / "bad.json")
    (tmp_path / "new.json").write_text(json.dumps({"format": "kfstudio-params",
                                                   "format_version": 9, "params": {}}))
    with pytest.raises(ParamsFormatError, match="newer kfstudio"):
        read_params(tmp_path / "new.json")


def test_allowed_pairs_equals_a_loop_over_pairs():
    rng = np.random.default_rng(0)
    quads = rng.uniform(0, 100, (2, 4, 2))
    sides = rng.integers(-1, 8, 30)
    pts = rng.uniform(0, 100, (40, 2))
    got = allowed_pairs(sides, pts, quads, 10.0)
    corners = quads.reshape(-1, 2)
    ends = np.roll(quads, -1, axis=1).reshape(-1, 2)
    for i, s in enumerate(sides):
        for j, p in enumerate(pts):
            if s < 0:
                want = True
            else:
                a, b = corners[s], ends[s]
                t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
                want = np.linalg.norm(p - (a + t * (b - a))) <= 10.0
            assert got[i, j] == want
    assert allowed_pairs(sides, pts, np.full((2, 4, 2), np.nan), 10.0) is None
    # a region the frame lacks (its colours did not fit): its points are not pruned, the
    # other region's are as before
    no_head = quads.copy()
    no_head[0] = np.nan
    part = allowed_pairs(sides, pts, no_head, 10.0)
    head = (sides >= 0) & (sides < 4)
    assert part[head].all() and head.any()
    np.testing.assert_array_equal(part[~head], got[~head])
    np.testing.assert_allclose(_segment_distances(np.array([[0.0, 5.0]]), np.zeros((1, 2)),
                                                  np.array([[10.0, 0.0]])), [[5.0]])


def test_arm_points_are_never_pruned(sample):
    library, _ = sample
    k = library.keyframes[0]
    sides = prunable_sides(k, library.skeleton, 0.08)
    sk = library.skeleton
    j = k.joints[:, :2]
    arm = [(sk.index(a), sk.index(b)) for a, b in (("r_shoulder", "r_elbow"),
                                                    ("r_elbow", "r_wrist"),
                                                    ("l_shoulder", "l_elbow"),
                                                    ("l_elbow", "l_wrist"))]
    d_arm = _segment_distances(k.edges.points, j[[a for a, _ in arm]],
                               j[[b for _, b in arm]]).min(axis=1)
    q = quadrangles(k.joints, sk)
    d_side = _segment_distances(k.edges.points, q.reshape(-1, 2),
                                np.roll(q, -1, axis=1).reshape(-1, 2)).min(axis=1)
    on_arm = d_arm <= d_side
    assert on_arm.sum() > 10 and (sides[on_arm] == -1).all()
    assert (sides >= 0).sum() > 10  # the torso and head outline are pruned


def test_quadrangles_follow_the_true_head_and_body(sample):
    library, truth = sample
    n = 120
    with open_video(SAMPLE / "video.mp4") as video:
        templates = templates_from_keyframes(library.keyframes, library.skeleton)
        boxes, _ = localise((video[t] for t in range(n)), templates)
        quads = track_quadrangles((video[t] for t in range(n)), boxes, library.keyframes,
                                  library.skeleton, LocaliseConfig())
    err = []
    for t in range(n):
        want = quadrangles(truth.joints[t], library.skeleton)
        err.append(np.linalg.norm(quads[t] - want, axis=-1).mean())
    height = np.median(boxes[:, 3] - boxes[:, 1])
    assert np.median(err) < 0.08 * height, np.median(err)


def test_quadrangles_are_not_reported_on_a_player_in_other_colours(sample):
    # the reference key frame's colours are one person's: on frames whose colours are not
    # theirs (here the sample with its colour channels swapped) nothing fits, and pruning
    # with a region that follows nothing would remove the true pairs
    library, _ = sample
    n = 40
    with open_video(SAMPLE / "video.mp4") as video:
        frames = [video[t] for t in range(n)]
    boxes, _ = localise(iter(frames), templates_from_keyframes(library.keyframes,
                                                               library.skeleton))
    cfg = LocaliseConfig()
    seen = track_quadrangles(iter(frames), boxes, library.keyframes, library.skeleton, cfg)
    assert np.isfinite(seen).all()
    other = [f[..., ::-1].copy() for f in frames]
    lost = track_quadrangles(iter(other), boxes, library.keyframes, library.skeleton, cfg)
    assert np.isnan(lost).all()
    # without the colour check the same filter reports quadrangles there
    loose = track_quadrangles(iter(other), boxes, library.keyframes, library.skeleton,
                              LocaliseConfig(body_fit=1.0))
    assert np.isfinite(loose).all()


def test_a_region_is_dropped_where_its_colours_do_not_fit():
    quads = np.arange(5 * 2 * 4 * 2, dtype=float).reshape(5, 2, 4, 2)
    fits = np.array([[0.001, 0.02], [0.02, 0.03], [0.002, 0.001], [0.001, 0.04],
                     [np.inf, np.inf]])
    out = _fitting(quads, fits, 0.01)
    # head: the median frame fits, so it is kept where it fits; body: the median frame does
    # not (someone else's colours), so it is dropped everywhere, also where it happened to fit
    np.testing.assert_array_equal(np.isfinite(out).all(axis=(2, 3)),
                                  [[True, False], [False, False], [True, False],
                                   [True, False], [False, False]])
    np.testing.assert_array_equal(out[0, 0], quads[0, 0])


def test_the_chain_pulls_an_outlier_back(sample):
    library, truth = sample
    k = library.keyframes[0]
    sk = library.skeleton
    with open_video(SAMPLE / "video.mp4") as video:
        image = video[k.frame]
    observed = np.zeros((14, 4))
    observed[:, :3] = truth.joints[k.frame]
    wrist = sk.index("r_wrist")
    observed[wrist, :2] += (0.0, 90.0)  # a wrong transfer, far off
    out = refine_joints(image, k, sk, sk.upper, observed, k.box, LocaliseConfig(),
                        colour=True, rng=np.random.default_rng(0))
    before = np.linalg.norm(observed[wrist, :2] - truth.joints[k.frame, wrist, :2])
    after = np.linalg.norm(out[wrist, :2] - truth.joints[k.frame, wrist, :2])
    assert after < 0.4 * before, (before, after)
    assert out[wrist, 3] < 0.5  # and says it did not trust the transfer
    others = [j for j in sk.upper if j != wrist]
    np.testing.assert_array_less(np.linalg.norm(out[others, :2] - observed[others, :2],
                                                axis=1), 12.0)
    again = refine_joints(image, k, sk, sk.upper, observed, k.box, LocaliseConfig(),
                          colour=True, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(out, again)


def test_the_outlier_mixture_fit_recovers_its_parameters():
    rng = np.random.default_rng(1)
    n, gamma, rho, side = 4000, 0.05, 0.2, 1.5
    inl = gamma * rng.standard_normal((n, 2))
    out = rng.uniform(-side / 2, side / 2, (n, 2))
    e = np.where(rng.random(n)[:, None] < rho, out, inl)
    g, r = fit_outlier_mixture(e, side * side)
    assert abs(g - gamma) < 0.1 * gamma and abs(r - rho) < 0.03
    with pytest.raises(ValueError, match="at least 10"):
        fit_outlier_mixture(e[:3], 1.0)


def test_link_residuals_are_zero_for_the_same_pose_and_see_a_bent_elbow(sample):
    library, truth = sample
    sk = library.skeleton
    j = truth.joints[:50]
    res = link_residuals(j, j, np.ones(50), sk)
    assert all(np.allclose(r, 0) and np.allclose(a, 0) for r, a in res.values())
    bent = j.copy()
    w, e = sk.index("r_wrist"), sk.index("r_elbow")
    d = bent[:, w, :2] - bent[:, e, :2]
    c, s = np.cos(0.3), np.sin(0.3)
    bent[:, w, :2] = bent[:, e, :2] + d @ np.array([[c, s], [-s, c]])
    rel, ang = link_residuals(bent, j, np.ones(50), sk)["r_wrist"]
    np.testing.assert_allclose(ang, 0.3, atol=1e-9)
    np.testing.assert_allclose(rel, 0, atol=1e-9)
    assert robust_sd(np.array([0.0, 1.0, -1.0, 100.0])) < 2
