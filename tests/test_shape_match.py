import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kfstudio.model import EdgeSet
from kfstudio.shape import (
    Matcher,
    NoMatch,
    OrderStructureMatcher,
    ShapeContextMatcher,
    edges_from_image,
    greedy_assignment,
    match,
    matching_distance,
    normalise_votes,
    optimal_assignment,
    type_histogram,
    vote_matrix,
)
from kfstudio.shape.match import FAST_RADIUS_FRACTION, FAST_RHO
from kfstudio.shape.reference import greedy_reference
from kfstudio.synth.outline import correspondence_accuracy, pose_pair

from .conftest import random_edges


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 9), st.integers(1, 9), st.booleans())
def test_greedy_matches_reference(seed, n_a, n_b, ties):
    rng = np.random.default_rng(seed)
    v = rng.integers(0, 4, (n_a, n_b)).astype(float) if ties else rng.random((n_a, n_b))
    got = [tuple(p) for p in greedy_assignment(v).tolist()]
    assert got == greedy_reference(v)


def test_optimal_assignment_beats_or_ties_greedy():
    rng = np.random.default_rng(0)
    for _ in range(20):
        v = rng.random((12, 15))
        g, o = greedy_assignment(v), optimal_assignment(v)
        assert v[o[:, 0], o[:, 1]].sum() >= v[g[:, 0], g[:, 1]].sum() - 1e-12


@pytest.mark.parametrize("model", ["translation", "similarity", "affine"])
def test_distance_is_zero_under_its_own_transform(model):
    rng = np.random.default_rng(1)
    pa = rng.uniform(0, 100, (30, 2))
    if model == "translation":
        pb = pa + [3.0, -7.0]
    elif model == "similarity":
        t = 0.3
        pb = 1.7 * pa @ np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]).T + [5, 1]
    else:
        pb = pa @ np.array([[1.2, 0.3], [-0.1, 0.8]]).T + [2, 2]
    d, transform = matching_distance(pa, pb, model)
    assert d == pytest.approx(0.0, abs=1e-16 if model == "translation" else 1e-18 + 1e-9)
    np.testing.assert_allclose(pa @ transform[:, :2].T + transform[:, 2], pb, atol=1e-8)


def test_translation_distance_is_variance_of_displacements():
    rng = np.random.default_rng(2)
    pa, pb = rng.random((20, 2)), rng.random((20, 2))
    d, _ = matching_distance(pa, pb)
    disp = pb - pa
    assert d == pytest.approx(np.sum(disp.var(axis=0)))


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(8, 16),
       st.sampled_from(["exact", "fast"]), st.sampled_from(["greedy", "optimal"]))
def test_noise_free_copy_matches_itself_one_to_one(seed, n, mode, assignment):
    rng = np.random.default_rng(seed)
    e = random_edges(rng, n)
    shuffled = e.subset(rng.permutation(n)).translated([12.5, -3.0])
    m = match(e, shuffled, mode=mode, assignment=assignment, rho=1.0, radius=1e9)
    assert len(m.pairs) == n
    np.testing.assert_allclose(e.points[m.pairs[:, 0]] + [12.5, -3.0],
                               shuffled.points[m.pairs[:, 1]])
    assert m.distance == pytest.approx(0.0, abs=1e-18)


def test_precomputed_histogram_is_accepted_and_equal():
    rng = np.random.default_rng(4)
    a, b = random_edges(rng, 20), random_edges(rng, 22)
    m1 = match(a, b, mode="exact")
    m2 = match(type_histogram(a), b, mode="exact")
    np.testing.assert_array_equal(m1.pairs, m2.pairs)
    assert m1.distance == m2.distance


def test_normalisations():
    rng = np.random.default_rng(5)
    a, b = random_edges(rng, 12), random_edges(rng, 12)
    ha, hb = type_histogram(a), type_histogram(b)
    v = vote_matrix(ha, hb)
    cos = normalise_votes(v, "cosine", ha, hb)
    assert 0 <= cos.min() and cos.max() <= 1 + 1e-12
    np.testing.assert_allclose(ha.row_norms(), np.linalg.norm(ha.matrix(), axis=1))
    np.testing.assert_allclose(cos, v / np.outer(ha.row_norms(), hb.row_norms()))
    rc = normalise_votes(v, "rowcol")
    np.testing.assert_allclose(rc * np.sqrt(np.outer(v.sum(1), v.sum(0))), v)
    with pytest.raises(ValueError, match="unknown normalisation"):
        normalise_votes(v, "softmax")


def test_empty_region_gives_empty_edges_and_a_no_match_with_reason():
    blank = np.zeros((60, 80), np.uint8)
    empty = edges_from_image(blank, (10, 10, 50, 50))
    assert len(empty) == 0
    key = random_edges(np.random.default_rng(0), 10)
    for matcher in (OrderStructureMatcher(), ShapeContextMatcher()):
        result = matcher.match(matcher.prepare(key), empty)
        assert isinstance(result, NoMatch) and not result
        assert "0 edge points" in result.reason
        assert result.distance == float("inf")
    assert not match(key, EdgeSet(np.zeros((3, 2)), np.zeros(3)))


def test_matchers_implement_the_interface():
    assert isinstance(OrderStructureMatcher(), Matcher)
    assert isinstance(ShapeContextMatcher(), Matcher)


@pytest.mark.parametrize("matcher", [OrderStructureMatcher(mode="exact"),
                                     OrderStructureMatcher(mode="fast"), ShapeContextMatcher()])
def test_matchers_find_most_correspondences_for_a_small_pose_change(matcher):
    rng = np.random.default_rng(10)
    scores = []
    for _ in range(3):
        a, b, truth = pose_pair(rng, 5.0, spacing=7.0)
        m = matcher.match(matcher.prepare(a), b)
        scores.append(correspondence_accuracy(m.pairs, truth, b))
    assert np.mean(scores) > 0.6


def test_fast_mode_shares_the_frame_histogram_across_key_frames():
    rng = np.random.default_rng(11)
    keys = [random_edges(rng, 20) for _ in range(3)]
    frame = random_edges(rng, 25)
    matcher = OrderStructureMatcher(mode="fast", radius=60.0)
    many = matcher.match_many([matcher.prepare(k) for k in keys], frame)
    single = [matcher.match(matcher.prepare(k), frame) for k in keys]
    for m1, m2 in zip(many, single, strict=True):
        np.testing.assert_array_equal(m1.pairs, m2.pairs)


@pytest.mark.parametrize("seed", range(4))
def test_chi2_costs_equal_the_numpy_reference(seed):
    from kfstudio.shape.shape_context import chi2_costs, chi2_costs_reference

    rng = np.random.default_rng(seed)
    ha = rng.random((int(rng.integers(1, 40)), 60)) * (rng.random((1, 60)) > 0.3)
    hb = rng.random((int(rng.integers(1, 40)), 60)) * (rng.random((1, 60)) > 0.3)
    ha /= np.maximum(ha.sum(axis=1, keepdims=True), 1e-12)
    hb /= np.maximum(hb.sum(axis=1, keepdims=True), 1e-12)
    np.testing.assert_allclose(chi2_costs(ha, hb), chi2_costs_reference(ha, hb), atol=1e-12)


def test_shape_context_match_many_equals_match():
    rng = np.random.default_rng(3)
    keys = [random_edges(rng, 30) for _ in range(3)]
    frame = random_edges(rng, 40)
    m = ShapeContextMatcher()
    prepared = m.prepare_many(keys)
    for one, many in zip([m.match(p, frame) for p in prepared], m.match_many(prepared, frame),
                         strict=True):
        assert one.distance == pytest.approx(many.distance)
        np.testing.assert_array_equal(one.pairs, many.pairs)


def test_inlier_own_cost_counts_only_pairs_displaced_like_the_median():
    rng = np.random.default_rng(3)
    a, b, _ = pose_pair(rng, 5.0, spacing=7.0)
    plain = OrderStructureMatcher(inlier=None)
    m = plain.match(plain.prepare(a), b)
    cos = normalise_votes(m.votes, "cosine", plain.prepare(a), plain.frame_histogram(
        b, plain.prepare(a).radius))
    # every pair an inlier: the plain own cost; none: 1
    assert OrderStructureMatcher(inlier=1e9).own_cost(a, b, cos, m.pairs) == pytest.approx(
        m.own_cost)
    assert OrderStructureMatcher(inlier=-1.0).own_cost(a, b, cos, m.pairs) == 1.0
    # by hand: pairs whose displacement is farther than 0.1 x height from the median count 0
    d = b.points[m.pairs[:, 1]] - a.points[m.pairs[:, 0]]
    off = np.hypot(*(d - np.median(d, axis=0)).T)
    height = max(np.ptp(a.points, axis=0).max(), 1.0)
    c = cos[m.pairs[:, 0], m.pairs[:, 1]]
    want = 1.0 - c[off <= 0.1 * height].sum() / len(c)
    got = OrderStructureMatcher(inlier=0.1)
    assert got.match(got.prepare(a), b).own_cost == pytest.approx(want)
    assert want >= m.own_cost


def test_pipeline_options_set_the_frame_sampling_and_the_locality_radius():
    """The speed curve's settings (benchmarks/speed_curve.py) reach the matcher, and a
    changed setting changes what keys a run's cached matches (the options' repr)."""
    from kfstudio.track.pipeline import PipelineOptions

    edges = random_edges(np.random.default_rng(3), 40)
    default = PipelineOptions().make_matcher()
    sparse = PipelineOptions(rho=0.125, radius_fraction=0.1).make_matcher()
    assert sparse.frame_sampling(5.0)["rho"] == 0.125
    assert default.frame_sampling(5.0)["rho"] == FAST_RHO
    height = 100.0
    assert sparse.shared_settings([edges], height)["radius"] == pytest.approx(10.0)
    assert default.shared_settings([edges], height)["radius"] == pytest.approx(
        FAST_RADIUS_FRACTION * height)
    assert repr(PipelineOptions(rho=0.125)) != repr(PipelineOptions())
