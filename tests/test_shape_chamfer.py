import numpy as np
import pytest

from kfstudio.model import EdgeSet
from kfstudio.shape import ChamferMatcher, Matcher, NoMatch
from kfstudio.synth.outline import correspondence_accuracy, pose_pair


def test_finds_a_pure_translation_and_scores_zero():
    rng = np.random.default_rng(0)
    a, _, _ = pose_pair(rng, 0.0)
    shift = np.array([7.3, -4.1])
    b = a.translated(shift)
    m = ChamferMatcher().match(ChamferMatcher().prepare(a), b)
    assert m.own_cost == pytest.approx(0.0, abs=0.6)  # the grid search lands within a pixel
    np.testing.assert_allclose(m.transform[:, 2], shift, atol=1e-9)  # residual on pairs: exact
    assert m.distance == pytest.approx(0.0, abs=1e-18)
    assert correspondence_accuracy(m.pairs, np.column_stack([np.arange(len(a))] * 2), b) == 1.0


def test_search_beats_centroid_alignment_under_clutter():
    rng = np.random.default_rng(1)
    a, b, truth = pose_pair(rng, 3.0, clutter=60)
    costs = {}
    for align in ("centroid", "search"):
        m = ChamferMatcher(align=align)
        costs[align] = m.match(m.prepare(a), b).own_cost
    assert costs["search"] <= costs["centroid"]
    m = ChamferMatcher()
    assert correspondence_accuracy(m.match(m.prepare(a), b).pairs, truth, b) > 0.7


def test_symmetric_variant_penalises_clutter():
    rng = np.random.default_rng(2)
    a, b, _ = pose_pair(rng, 0.0)
    cluttered = EdgeSet(np.vstack([b.points, rng.uniform(0, 200, (80, 2))]),
                        np.concatenate([b.angles, rng.uniform(0, np.pi, 80)]))
    one, sym = ChamferMatcher(), ChamferMatcher(symmetric=True)
    assert one.match(one.prepare(a), cluttered).own_cost < 1.0
    assert sym.match(sym.prepare(a), cluttered).own_cost > 2.0


def test_interface_and_no_match():
    m = ChamferMatcher()
    assert isinstance(m, Matcher)
    assert isinstance(m.match(m.prepare(pose_pair(np.random.default_rng(3), 1)[0]),
                              EdgeSet.empty()), NoMatch)
    assert not m.prepare(EdgeSet(np.zeros((2, 2)), np.zeros(2)))
