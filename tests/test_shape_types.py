import itertools
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kfstudio.model import EdgeSet
from kfstudio.shape import PAPER_PARTS, order_type, type_histogram, vote_matrix
from kfstudio.shape.histogram import keep_subset_reference
from kfstudio.shape.reference import (
    histogram_reference,
    order_type_reference,
    typed_subsets_reference,
    vote_matrix_reference,
)
from kfstudio.shape.votes import vote_matrix_scipy

from .conftest import random_edges


def _degenerate_config(rng, kind):
    if kind == 0:  # integer grid: collinear triples, coincident points, zero sides
        return rng.integers(0, 4, (4, 2)).astype(float), rng.integers(0, 4, 4) * np.pi / 4
    if kind == 1:  # three collinear points
        t = rng.uniform(-2, 2, 3)
        d = rng.normal(size=2)
        p = np.vstack([rng.uniform(0, 10, 2) + np.outer(t, d), rng.uniform(0, 10, (1, 2))])
        return p, rng.uniform(0, np.pi, 4)
    if kind == 2:  # parallel tangents
        return rng.uniform(0, 50, (4, 2)), np.full(4, rng.uniform(0, np.pi))
    # vertical tangents and equal x coordinates
    p = rng.uniform(0, 50, (4, 2))
    p[1, 0] = p[0, 0]
    return p, np.array([np.pi / 2, -np.pi / 2, 3 * np.pi / 2, rng.uniform(0, np.pi)])


def test_order_type_matches_reference_on_10000_configurations():
    rng = np.random.default_rng(2024)
    mismatches = []
    for trial in range(10_002):
        if trial % 3 == 0:
            pts, ang = _degenerate_config(rng, (trial // 3) % 4)
        else:
            pts, ang = rng.uniform(-100, 300, (4, 2)), rng.uniform(-4, 4, 4)
        if order_type(pts, ang) != order_type_reference(pts, ang):
            mismatches.append(trial)
    assert mismatches == []


@pytest.mark.parametrize("parts", [PAPER_PARTS, ("points",), ("sides", "lines")])
def test_selected_parts_match_reference(parts):
    rng = np.random.default_rng(7)
    for trial in range(600):
        pts, ang = _degenerate_config(rng, trial % 4) if trial % 2 else (
            rng.uniform(0, 100, (4, 2)), rng.uniform(0, np.pi, 4))
        assert order_type(pts, ang, parts) == order_type_reference(pts, ang, parts)


def test_code_packing_and_digit_order():
    # points first: the most significant digit is det[p1 p2 p3]; a code has 26 base-3 digits
    code = order_type([[0, 0], [2, 0], [1, 1], [0, 3]], [0.1, 0.5, 1.0, 2.0])
    digits = [(code // 3 ** (25 - k)) % 3 for k in range(26)]
    assert code < 3**26
    assert digits[:3] == [2, 2, 2]  # counter-clockwise labelling makes (123) (124) (134) > 0
    assert order_type([[0, 0], [2, 0], [1, 1], [0, 3]], [0.1, 0.5, 1.0, 2.0], ("points",)) < 81


@pytest.mark.parametrize("n, grid", [(10, False), (11, True), (12, False), (13, True), (14, False)])
def test_histogram_and_votes_equal_brute_force(n, grid):
    rng = np.random.default_rng(n)
    a, b = random_edges(rng, n, grid=grid), random_edges(rng, n - 1, grid=grid)
    ha, hb = type_histogram(a), type_histogram(b)
    ref = histogram_reference(a.points, a.angles)
    col = {int(c): x for x, c in enumerate(ha.codes)}
    dense = np.zeros_like(ha.counts)
    for (code, r), cnt in ref.items():
        for i, v in cnt.items():
            dense[i, col[code], r] = v
    np.testing.assert_array_equal(ha.counts, dense)
    votes = vote_matrix(ha, hb)
    brute = vote_matrix_reference(a.points, a.angles, b.points, b.angles)
    np.testing.assert_array_equal(votes, brute)


@pytest.mark.parametrize("rho, radius", [(1.0, None), (0.4, None), (1.0, 45.0), (0.5, 60.0)])
def test_dense_and_sparse_forms_agree(rho, radius):
    rng = np.random.default_rng(8)
    a, b = random_edges(rng, 30), random_edges(rng, 26, grid=True)
    kw = dict(rho=rho, radius=radius, seed=3)
    da, sa = (type_histogram(a, representation=r, **kw) for r in ("dense", "sparse"))
    db, sb = (type_histogram(b, representation=r, **kw) for r in ("dense", "sparse"))
    assert sa.dense is None and da.sparse is None
    order_d, order_s = np.argsort(da.codes), np.argsort(sa.codes)
    np.testing.assert_array_equal(da.codes[order_d], sa.codes[order_s])
    np.testing.assert_array_equal(da.counts[:, order_d], sa.counts[:, order_s])
    np.testing.assert_allclose(da.row_norms(), sa.row_norms())
    expected = vote_matrix(da, db)
    for ha, hb in ((sa, sb), (da, sb), (sa, db)):
        np.testing.assert_array_equal(vote_matrix(ha, hb), expected)
        np.testing.assert_array_equal(vote_matrix_scipy(ha, hb), expected)


@pytest.mark.parametrize("seed", range(6))
def test_sparse_vote_kernel_equals_scipy_product(seed):
    # random sizes, radii and sampling: the kernel against scipy's product of the same H
    rng = np.random.default_rng(100 + seed)
    a = random_edges(rng, int(rng.integers(8, 90)), grid=bool(seed % 2))
    b = random_edges(rng, int(rng.integers(8, 120)), grid=bool(seed % 3 == 0))
    radius = float(rng.uniform(20, 80))
    ha = type_histogram(a, radius=radius, representation="sparse")
    hb = type_histogram(b, radius=radius, rho=float(rng.uniform(0.2, 1.0)), seed=seed,
                        representation="sparse")
    np.testing.assert_array_equal(vote_matrix(ha, hb), vote_matrix_scipy(ha, hb))
    norms = np.sqrt(np.asarray(hb.sparse.multiply(hb.sparse).sum(axis=1)).ravel())
    np.testing.assert_allclose(hb.row_norms(), norms)


def test_histogram_rows_and_total():
    rng = np.random.default_rng(1)
    h = type_histogram(random_edges(rng, 30))
    rows = h.counts.reshape(30, -1).sum(axis=1)
    np.testing.assert_array_equal(rows, np.full(30, 29 * 28 * 27 // 6))
    assert h.counts.sum() == 4 * 27405
    assert h.n_subsets == 27405


def test_two_workers_equal_one():
    rng = np.random.default_rng(5)
    e = random_edges(rng, 40)
    h1 = type_histogram(e, workers=1)
    from kfstudio.shape import histogram as hist_mod

    groups = hist_mod._split_work(np.arange(39, -1, -1), 2)
    assert len(groups) == 2 and sorted(np.concatenate(groups)) == list(range(40))
    results = [hist_mod._kernel.build_counts(*_kernel_args(e, g)) for g in groups]
    codes, counts = hist_mod._merge(results, 40)
    o1, o2 = np.argsort(h1.codes), np.argsort(codes)
    np.testing.assert_array_equal(h1.codes[o1], codes[o2])
    np.testing.assert_array_equal(h1.counts[:, o1], counts[:, o2])
    assert sum(r[2] for r in results) == h1.n_subsets


def _kernel_args(e, i_values):
    from kfstudio.shape import histogram

    order, ph, q, pd, pw, ttable = histogram.kernel_inputs(e, histogram.normalise_parts(None))
    nbr, n_nbr, adj = histogram._neighbours(ph[:, :2], None)
    return (ph, q, pd, pw, ttable, order, i_values, nbr, n_nbr, adj, False,
            histogram._seed_mix(0), histogram.sample_threshold(1.0), False, 64, False, 0)


def _equal_type_pairs(a, b):
    ca = Counter(c for c, _ in typed_subsets_reference(a.points, a.angles))
    cb = Counter(c for c, _ in typed_subsets_reference(b.points, b.angles))
    return sum(ca[c] * cb[c] for c in ca)


coords = st.floats(-1000, 1000, allow_nan=False, allow_infinity=False)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(6, 11), coords, coords,
       st.floats(0.01, 100), st.booleans())
def test_types_and_votes_invariant_to_translation_and_scale(seed, n, dx, dy, scale, grid):
    rng = np.random.default_rng(seed)
    a, b = random_edges(rng, n, grid=grid), random_edges(rng, n, grid=grid)
    if grid:  # keep exact arithmetic: integer offsets and power-of-two scales
        dx, dy, scale = round(dx), round(dy), 2.0 ** round(np.log2(scale))
    moved = EdgeSet(a.points * scale + [dx, dy], a.angles)
    for combo in itertools.combinations(range(n), 4):
        c = list(combo)
        assert order_type(a.points[c], a.angles[c]) == order_type(moved.points[c], moved.angles[c])
    hb = type_histogram(b)
    np.testing.assert_array_equal(vote_matrix(type_histogram(a), hb),
                                  vote_matrix(type_histogram(moved), hb))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(5, 12), st.booleans())
def test_relabelling_b_permutes_columns(seed, n, grid):
    # Coincident points are told apart by their index, so relabelling changes their types;
    # the property holds for distinct points (grids of distinct cells still give many zeros).
    rng = np.random.default_rng(seed)
    a = random_edges(rng, n, grid=grid)
    b = random_edges(rng, n)
    if grid:
        cells = rng.choice(36, n, replace=False)
        b = EdgeSet(np.column_stack([cells % 6, cells // 6]).astype(float),
                    rng.integers(0, 4, n) * np.pi / 4)
    perm = rng.permutation(n)
    ha = type_histogram(a)
    v = vote_matrix(ha, type_histogram(b))
    v_perm = vote_matrix(ha, type_histogram(b.subset(perm)))
    np.testing.assert_array_equal(v_perm, v[:, perm])


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(5, 9), st.booleans())
def test_total_votes_are_four_per_equal_type_pair(seed, n, grid):
    rng = np.random.default_rng(seed)
    a, b = random_edges(rng, n, grid=grid), random_edges(rng, n + 1, grid=grid)
    v = vote_matrix(type_histogram(a), type_histogram(b))
    assert v.sum() == 4 * _equal_type_pairs(a, b)


@pytest.mark.parametrize("seed", range(3))
def test_sampled_local_subsets_are_exactly_those_the_hash_keeps(seed):
    # every subset the kernel lists is one keep_subset_reference keeps, and none is missed
    rng = np.random.default_rng(40 + seed)
    e = random_edges(rng, 40)
    radius, rho = 70.0, 0.35
    h = type_histogram(e, rho=rho, radius=radius, seed=seed, representation="sparse")
    pts = e.points
    expected = {c for c in itertools.combinations(range(len(e)), 4)
                if all(np.hypot(*(pts[x] - pts[y])) <= radius
                       for x, y in itertools.combinations(c, 2))
                and keep_subset_reference(c, seed, rho)}
    assert h.n_subsets == len(expected) > 0
    from kfstudio.shape import _kernel
    from kfstudio.shape import histogram as hist_mod

    parts = hist_mod.normalise_parts(None)
    order, ph, q, pd, pw, ttable = hist_mod.kernel_inputs(e, parts)
    nbr, n_nbr, adj = hist_mod._neighbours(ph[:, :2], radius)
    *_, labels = _kernel.build_counts(
        ph, q, pd, pw, ttable, order, np.arange(len(e)), nbr, n_nbr, adj, True,
        hist_mod._seed_mix(seed), hist_mod.sample_threshold(rho), True, 64, True, 64)
    assert {tuple(sorted(int(x) for x in row)) for row in labels} == expected
    assert len(labels) == len(expected)


def test_sampling_is_deterministic_unbiased_and_follows_the_hash():
    rng = np.random.default_rng(3)
    e = random_edges(rng, 16)
    full = type_histogram(e)
    rho = 0.3
    kept_ref = sum(keep_subset_reference(c, 11, rho) for c in itertools.combinations(range(16), 4))
    h = type_histogram(e, rho=rho, seed=11)
    assert h.n_subsets == kept_ref
    h2 = type_histogram(e, rho=rho, seed=11)
    np.testing.assert_array_equal(h.counts, h2.counts)
    # mean over seeds -> rho H (per entry, relative to the whole H's scale)
    col = {int(c): x for x, c in enumerate(full.codes)}
    total = np.zeros(full.counts.shape)
    seeds = 400
    for s in range(seeds):
        hs = type_histogram(e, rho=rho, seed=s)
        idx = [col[int(c)] for c in hs.codes]
        total[:, idx] += hs.counts
    mean = total / seeds
    expected = rho * full.counts
    # binomial: sd per entry = sqrt(rho (1 - rho) H / seeds); allow 5 sd on the worst entry
    sd = np.sqrt(rho * (1 - rho) * np.maximum(full.counts, 1) / seeds)
    assert np.max(np.abs(mean - expected) / sd) < 5.5
    assert abs(mean.sum() / expected.sum() - 1) < 0.01


def test_radius_keeps_only_local_subsets():
    rng = np.random.default_rng(4)
    e = random_edges(rng, 25)
    radius = 40.0
    d = np.hypot(*(e.points[:, None] - e.points[None]).transpose(2, 0, 1))
    local = [c for c in itertools.combinations(range(25), 4)
             if all(d[i, j] <= radius for i, j in itertools.combinations(c, 2))]
    h = type_histogram(e, radius=radius)
    assert h.n_subsets == len(local)
    expect = Counter()
    for c in local:
        for i in c:
            expect[i] += 1
    np.testing.assert_array_equal(h.counts.sum(axis=(1, 2)), [expect[i] for i in range(25)])


@pytest.mark.parametrize(
    "points, angles, message",
    [
        (np.zeros((3, 2)), np.zeros(3), "at least 4 points"),
        ([[0, 0], [1, np.nan], [2, 2], [3, 1]], np.zeros(4), "finite"),
        ([[0, 0], [1, np.inf], [2, 2], [3, 1]], np.zeros(4), "finite"),
        (np.zeros((5, 2)), np.zeros(4), "same length"),
        (np.zeros((5, 3)), np.zeros(5), "shape"),
    ],
)
def test_bad_input_names_the_problem(points, angles, message):
    with pytest.raises(ValueError, match=message):
        type_histogram(EdgeSet(points, angles))


def test_bad_parameters():
    e = random_edges(np.random.default_rng(0), 8)
    with pytest.raises(ValueError, match="rho"):
        type_histogram(e, rho=0)
    with pytest.raises(ValueError, match="radius"):
        type_histogram(e, radius=-1)
    with pytest.raises(ValueError, match="unknown type parts"):
        type_histogram(e, parts=("colour",))
    with pytest.raises(ValueError, match="exactly 4"):
        order_type(np.zeros((5, 2)), np.zeros(5))


@pytest.mark.parametrize("seed", range(4))
def test_listed_csc_kernel_equals_the_numpy_form(seed):
    from kfstudio.shape import histogram as hist_mod

    rng = np.random.default_rng(200 + seed)
    n, k = int(rng.integers(4, 60)), int(rng.integers(0, 3000))
    codes = rng.integers(0, 3**int(rng.integers(2, 26)), k)
    labels = np.array([rng.choice(n, 4, replace=False) for _ in range(k)],
                      np.int32).reshape(k, 4)
    results = [(None, None, k, codes, labels)]
    c1, h1 = hist_mod._sparse_from_lists(results, n)
    c2, h2 = hist_mod.sparse_from_lists_numpy(results, n)
    # the same codes (the kernel keeps them in first-seen order) and the same matrix with
    # its columns in that order; one stored value per (row, column)
    order = np.argsort(c1)
    np.testing.assert_array_equal(c1[order], c2)
    cols = (order[:, None] * 4 + np.arange(4)).ravel()
    np.testing.assert_array_equal(h1.toarray()[:, cols], h2.toarray())
    assert h1.nnz == h2.nnz and h1.shape == h2.shape


def test_code_lookup_equals_intersect1d():
    from kfstudio.shape import _kernel

    rng = np.random.default_rng(7)
    a = rng.choice(3**20, 3000, replace=False)
    b = np.concatenate([rng.choice(a, 500, replace=False), rng.choice(3**20, 4000)])
    b = np.unique(b)
    rng.shuffle(b)
    got = _kernel.look_up_codes(b, *_kernel.code_table(a))
    want = np.full(len(b), -1)
    _, ia, ib = np.intersect1d(a, b, assume_unique=True, return_indices=True)
    want[ib] = ia
    np.testing.assert_array_equal(got, want)
    assert (_kernel.look_up_codes(b, *_kernel.code_table(a[:0])) == -1).all()


@pytest.mark.parametrize("seed", range(5))
def test_neighbour_kernel_equals_all_pairs(seed):
    from kfstudio.shape import histogram as hist_mod

    rng = np.random.default_rng(300 + seed)
    n = int(rng.integers(1, 300))
    pts = rng.uniform(0, 200, (n, 2))
    if seed % 2:
        pts = np.round(pts / 10) * 10  # ties and pairs exactly at the radius
    pts = pts[np.lexsort((np.arange(n), pts[:, 1], pts[:, 0]))]
    radius = 20.0 if seed % 2 else float(rng.uniform(5, 60))
    got = hist_mod._neighbours(pts, radius)
    want = hist_mod.neighbours_numpy(pts, radius)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("n", [63, 64, 65, 130, 200])
def test_listed_local_subsets_across_several_words(n):
    # the listing reads its candidates from 64-bit adjacency words: with more points than
    # one word holds (and at the words' edges) it lists exactly the local subsets the hash
    # keeps, each once, as a plain enumeration over the neighbour sets finds them
    from kfstudio.shape import _kernel
    from kfstudio.shape import histogram as hist_mod

    rng = np.random.default_rng(500 + n)
    e = EdgeSet(np.round(rng.uniform(0, 160, (n, 2))), rng.uniform(-np.pi, np.pi, n))
    radius, rho, seed = 30.0, 0.5, n
    pts = e.points
    near = [{y for y in range(n) if y != x and np.hypot(*(pts[x] - pts[y])) <= radius}
            for x in range(n)]
    expected = {c for i in range(n) for j in near[i] if j > i for k in near[i] & near[j]
                if k > j for l in near[i] & near[j] & near[k] if l > k
                for c in [(i, j, k, l)] if keep_subset_reference(c, seed, rho)}
    h = type_histogram(e, rho=rho, radius=radius, seed=seed, representation="sparse")
    assert h.n_subsets == len(expected) > 0
    parts = hist_mod.normalise_parts(None)
    order, ph, q, pd, pw, ttable = hist_mod.kernel_inputs(e, parts)
    nbr, n_nbr, adj = hist_mod._neighbours(ph[:, :2], radius)
    bits = _kernel.adjacency_bits(nbr, n_nbr, n)
    unpacked = np.unpackbits(bits.view(np.uint8), axis=1, bitorder="little")[:, :n]
    np.testing.assert_array_equal(unpacked.astype(bool), adj & ~np.eye(n, dtype=bool))
    # a capacity too small for them: the kernel says so and build_counts calls it again
    kept, _, labels = _kernel.list_subsets(
        ph, q, pd, pw, ttable, order, np.arange(n), nbr, n_nbr,
        hist_mod._seed_mix(seed), hist_mod.sample_threshold(rho), True, len(expected))
    assert kept == len(expected)
    assert _kernel.list_subsets(
        ph, q, pd, pw, ttable, order, np.arange(n), nbr, n_nbr,
        hist_mod._seed_mix(seed), hist_mod.sample_threshold(rho), True, len(expected) - 1)[0] == -1
    *_, again = _kernel.build_counts(
        ph, q, pd, pw, ttable, order, np.arange(n), nbr, n_nbr, adj, True,
        hist_mod._seed_mix(seed), hist_mod.sample_threshold(rho), True, 64, True, 8)
    assert {tuple(sorted(int(x) for x in row)) for row in labels} == expected
    np.testing.assert_array_equal(again, labels)
    # the counting path (no adjacency words) counts the same histogram
    dense = type_histogram(e, rho=rho, radius=radius, seed=seed, representation="dense")
    np.testing.assert_array_equal(h.counts[:, np.argsort(h.codes)],
                                  dense.counts[:, np.argsort(dense.codes)])


def test_sampled_listing_without_radius_equals_counting():
    # without a radius every pair is adjacent: the listing's words hold all later points
    rng = np.random.default_rng(77)
    e = random_edges(rng, 70)
    kw = dict(rho=0.05, seed=5)
    listed = type_histogram(e, representation="sparse", **kw)
    counted = type_histogram(e, representation="dense", **kw)
    assert listed.n_subsets == counted.n_subsets > 0
    np.testing.assert_array_equal(listed.counts[:, np.argsort(listed.codes)],
                                  counted.counts[:, np.argsort(counted.codes)])


@pytest.mark.parametrize("radius", [None, 25.0])
def test_listed_pair_digits_are_the_full_tables_on_the_pairs_read(radius):
    # the histogram computes pair digits only for the pairs its kernel reads: those equal
    # the full table's, and the histogram equals one built from the full table
    from kfstudio.shape import _kernel
    from kfstudio.shape import histogram as hist_mod

    rng = np.random.default_rng(9)
    e = random_edges(rng, 90)
    parts = hist_mod.normalise_parts(None)
    order, ph, q, full, pw, ttable = hist_mod.kernel_inputs(e, parts)
    *_, listed, _, _, (nbr, n_nbr, adj) = hist_mod.kernel_inputs(e, parts, radius,
                                                                  neighbours=True)
    rows = np.repeat(np.arange(len(e)), n_nbr)
    cols = np.concatenate([nbr[x, : n_nbr[x]] for x in range(len(e))])
    np.testing.assert_array_equal(listed[rows, cols], full[rows, cols])
    assert (listed[~np.isin(np.arange(len(e))[:, None] * len(e) + np.arange(len(e)),
                            rows * len(e) + cols)] == 0).all()
    args = (ph, q, None, pw, ttable, order, np.arange(len(e)), nbr, n_nbr, adj,
            radius is not None, hist_mod._seed_mix(1), hist_mod.sample_threshold(0.3), True,
            64, True, 64)
    with_full = _kernel.build_counts(*args[:2], full, *args[3:])
    with_listed = _kernel.build_counts(*args[:2], listed, *args[3:])
    for a, b in zip(with_full, with_listed, strict=True):
        np.testing.assert_array_equal(a, b)
