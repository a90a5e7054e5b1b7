"""Numba kernels that build the type histogram H (DESIGN sections 2-3).

Points are first sorted by (x, y, index), so in every enumerated subset i < j < k < l the
point i is the leftmost, i.e. canonical label 1; the counter-clockwise order of j, k, l
around i (ties: nearer first, which is rank order along a ray) picks one of six label
permutations. Every sign is a 3x3 determinant or a pair table lookup; pair terms are
premultiplied by their digit weights so a code is a sum of lookups.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
from numba import njit

from .definition import EPS_DET, ORDERED_PAIRS, PAIRS, TRIPLES, digit_weights

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_FLUSH = 2048  # pending increments per point before its row is updated


def _case_tables():
    """For each case (bjk, bjl, bkl): label permutation of (j, k, l) and triple lookups."""
    perm = np.zeros((8, 3), np.int64)
    tri = np.zeros((8, 4), np.int64)  # rank triple id: 0 ijk, 1 ijl, 2 ikl, 3 jkl
    flip = np.zeros((8, 4), np.int64)
    rank_triples = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]
    for c in range(8):
        before = {(1, 2): bool(c & 4), (1, 3): bool(c & 2), (2, 3): bool(c & 1)}
        best = (0, 1, 2)
        for order in itertools.permutations((0, 1, 2)):
            ranks = [o + 1 for o in order]
            ok = all(
                before[(min(a, b), max(a, b))] == (a < b)
                for x, a in enumerate(ranks)
                for b in ranks[x + 1 :]
            )
            if ok:
                best = order
                break
        # Intransitive cases only arise within eps of a degeneracy: keep rank order.
        perm[c] = best
        labels = [0] + [o + 1 for o in best]
        for t, (a, b, d) in enumerate(TRIPLES):
            trip = (labels[a], labels[b], labels[d])
            tri[c, t] = rank_triples.index(tuple(sorted(trip)))
            inversions = sum(trip[x] > trip[y] for x in range(3) for y in range(x + 1, 3))
            flip[c, t] = inversions % 2
    return perm, tri, flip


PERM, TRI, FLIP = _case_tables()


def _label_positions():
    """POS[c] = canonical labels (1..3) of j, k, l in case c."""
    pos = np.zeros((8, 3), np.int64)
    for c in range(8):
        for label, x in enumerate(PERM[c]):
            pos[c, x] = label + 1
    return pos


POS = _label_positions()
# OPIDX[a, b] = index of the ordered label pair (a, b) in ORDERED_PAIRS (-1 on the diagonal)
OPIDX = np.full((4, 4), -1, np.int64)
for _n, (_a, _b) in enumerate(ORDERED_PAIRS):
    OPIDX[_a, _b] = _n


def pair_weights(weights) -> np.ndarray:
    """(12, 27) int64: the code contribution of a pair from its three digits.

    ``pair_weights(w)[OPIDX[a, b], pair_digits[x, y]]`` is the contribution when point x
    has canonical label a and point y label b (direction digit plus both side digits).
    """
    w_dir, w_side = weights["directions"], weights["sides"]
    table = np.zeros((12, 27), np.int64)
    for p, (a, b) in enumerate(PAIRS):
        w_ab = w_side[ORDERED_PAIRS.index((a, b))]
        w_ba = w_side[ORDERED_PAIRS.index((b, a))]
        for code in range(27):
            dd, s_xy, s_yx = code // 9, code // 3 % 3, code % 3
            # x labelled a, y labelled b: direction psi_x - psi_y, sides q_y.p_x and q_x.p_y
            table[OPIDX[a, b], code] = dd * w_dir[p] + s_xy * w_ab + s_yx * w_ba
            # x labelled b, y labelled a: the direction digit flips (2 - d), sides swap roles
            table[OPIDX[b, a], code] = (2 - dd) * w_dir[p] + s_yx * w_ab + s_xy * w_ba
    return table


@njit(cache=True)
def pair_digits(psi, ph, q, eps_angle):
    """(n, n) int8: 9 d_dir + 3 d_side(x on y's line) + d_side(y on x's line) per pair.

    d_dir = sign(psi_x - psi_y) + 1, d_side(x on y's line) = sign(q_y . p_x) + 1. One byte
    per pair keeps the kernel's lookups in cache (a premultiplied table per label pair
    would be 12 n^2 int64)."""
    n = len(psi)
    out = np.empty((n, n), np.int8)
    for x in range(n):
        for y in range(n):
            out[x, y] = _pair_digit(psi, ph, q, eps_angle, x, y)
    return out


@njit(cache=True)
def pair_digits_listed(psi, ph, q, eps_angle, nbr, n_nbr):
    """``pair_digits`` only for the pairs (x, nbr[x, a]) the lists hold, 0 elsewhere."""
    n = len(psi)
    out = np.zeros((n, n), np.int8)
    for x in range(n):
        for a in range(n_nbr[x]):
            out[x, nbr[x, a]] = _pair_digit(psi, ph, q, eps_angle, x, nbr[x, a])
    return out


@njit(cache=True, inline="always")
def _pair_digit(psi, ph, q, eps_angle, x, y):
    diff = psi[x] - psi[y]
    dd = 1 + (diff > eps_angle) - (diff < -eps_angle)
    return dd * 9 + _digit(_dot(ph[x], q[y]), EPS_DET) * 3 + _digit(_dot(ph[y], q[x]), EPS_DET)


def pair_tables(psi, ph, q, weights, eps_angle):
    """Premultiplied pair contributions (12, n, n) int64 (the numpy baseline's form).

    tables[OPIDX[a, b], x, y] is the code contribution of the pair when point x has
    canonical label a and point y label b (direction digit plus both side digits).
    """
    digits = pair_digits(psi, ph, q, eps_angle).astype(np.int64)
    return pair_weights(weights)[:, digits]


def triple_table(weights):
    """Code contribution of the point and line digits, indexed by the rank-order digits.

    Index = (o_ijk 27 + o_ijl 9 + o_ikl 3 + o_jkl) 81 + (same for the lines), where each
    digit is sign + 1 of the determinant of the rank-ordered triple; the case (label
    permutation) follows from the first three point digits.
    """
    w_pts, w_lines = weights["points"], weights["lines"]
    table = np.zeros(81 * 81, np.int64)
    for idx in range(81 * 81):
        do = [(idx // 81 // 3 ** (3 - r)) % 3 for r in range(4)]
        dl = [(idx % 81 // 3 ** (3 - r)) % 3 for r in range(4)]
        c = (do[0] >= 1) * 4 + (do[1] >= 1) * 2 + (do[2] >= 1)
        total = 0
        for t in range(4):
            dp, dq = do[TRI[c, t]], dl[TRI[c, t]]
            if FLIP[c, t]:
                dp, dq = 2 - dp, 2 - dq
            total += dp * int(w_pts[t]) + dq * int(w_lines[t])
        table[idx] = total
    return table


@functools.lru_cache(maxsize=16)
def triple_table_cached(parts: tuple[str, ...]) -> np.ndarray:
    table = triple_table(digit_weights(parts))
    table.setflags(write=False)
    return table


@njit(cache=True, inline="always")
def _digit(v, eps):
    return 1 + (v > eps) - (v < -eps)


@njit(cache=True, inline="always")
def _cross(a, b):
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


@njit(cache=True, inline="always")
def _dot(a, c):
    return a[0] * c[0] + a[1] * c[1] + a[2] * c[2]


@njit(cache=True, inline="always")
def _splitmix(x):
    x = x + np.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


@njit(cache=True, inline="always")
def _subset_key(a, b, c, d):
    # sort four original indices (a small network), pack 16 bits each
    if a > b:
        a, b = b, a
    if c > d:
        c, d = d, c
    if a > c:
        a, c = c, a
    if b > d:
        b, d = d, b
    if b > c:
        b, c = c, b
    return np.uint64(a) | (np.uint64(b) << 16) | (np.uint64(c) << 32) | (np.uint64(d) << 48)


@njit(cache=True)
def keep_subset(a, b, c, d, seed_mix, threshold):
    """Whether the subset of original indices {a, b, c, d} is kept by rho-sampling."""
    h = _splitmix(_subset_key(a, b, c, d) ^ seed_mix)
    return (h >> np.uint64(11)) < threshold


# trailing zeros of a 64-bit word with one bit set: de Bruijn multiply and table
_DEBRUIJN = np.uint64(0x03F79D71B4CB0A89)
_CTZ = np.zeros(64, np.int64)
for _b in range(64):
    _CTZ[(((1 << _b) * 0x03F79D71B4CB0A89) & ((1 << 64) - 1)) >> 58] = _b


@njit(cache=True, nogil=True)
def adjacency_bits(nbr, n_nbr, n):
    """(n, ceil(n / 64)) uint64: bit y of row x set when x and y are neighbours (the
    relation ``nbr``/``n_nbr`` lists by higher rank, made symmetric; no diagonal)."""
    out = np.zeros((n, (n + 63) >> 6), np.uint64)
    for x in range(n):
        for a in range(n_nbr[x]):
            y = nbr[x, a]
            out[x, y >> 6] |= np.uint64(1) << np.uint64(y & 63)
            out[y, x >> 6] |= np.uint64(1) << np.uint64(x & 63)
    return out


@njit(cache=True)
def _rehash(keys, vals, bits):
    size = 1 << bits
    new_keys = np.full(size, -1, np.int64)
    new_vals = np.zeros(size, np.int64)
    shift = np.uint64(64 - bits)
    mask = size - 1
    for s in range(len(keys)):
        if keys[s] >= 0:
            h = np.int64((np.uint64(keys[s]) * _GOLDEN) >> shift)
            while new_keys[h] >= 0:
                h = (h + 1) & mask
            new_keys[h] = keys[s]
            new_vals[h] = vals[s]
    return new_keys, new_vals


@njit(cache=True, inline="always")
def _triple(ph, q, i, j, k, cij_p, cij_q):
    """What every subset (i, j, k, .) shares: the digits of the triple i, j, k (as the
    base of the triple table's index, and o_ijk that picks the case) and the cross
    products the fourth point is read against."""
    o_ijk = _digit(_dot(ph[k], cij_p), EPS_DET)
    l_ijk = _digit(_dot(q[k], cij_q), EPS_DET)
    return (o_ijk, o_ijk * (27 * 81) + l_ijk * 27, _cross(ph[i], ph[k]),
            _cross(ph[j], ph[k]), _cross(q[i], q[k]), _cross(q[j], q[k]))


@njit(cache=True, inline="always")
def _candidates(cand, nbr, n_nbr, adjw, use_radius, i, j, k, w_last):
    """Fill ``cand`` with the points l > k that may complete the subset (i, j, k, l);
    their number. With a radius: the points adjacent to i, j and k at once, one 64-bit
    word of the three adjacency rows at a time (their AND holds only the local subsets,
    about a fifth of k's neighbours); else every later point (rank order either way)."""
    if not use_radius:
        for c in range(n_nbr[k]):
            cand[c] = nbr[k, c]
        return n_nbr[k]
    n_cand = 0
    w = (k + 1) >> 6
    if w > w_last:
        return 0
    word = adjw[i, w] & adjw[j, w] & adjw[k, w] & ~(
        (np.uint64(1) << np.uint64((k + 1) & 63)) - np.uint64(1))
    while True:
        while word != 0:
            low = word & (~word + np.uint64(1))
            cand[n_cand] = (w << 6) + _CTZ[(low * _DEBRUIJN) >> np.uint64(58)]
            n_cand += 1
            word ^= low
        if w == w_last:
            return n_cand
        w += 1
        word = adjw[i, w] & adjw[j, w] & adjw[k, w]


@njit(cache=True, inline="always")
def _code(ph, q, pd, pw, ttable, i, j, k, l, cij_p, cij_q, t):
    """Type code of the subset (i, j, k, l) of rank-ordered points and the canonical labels
    of j, k, l; ``t`` is ``_triple`` of (i, j, k)."""
    o_ijk, base, cik_p, cjk_p, cik_q, cjk_q = t
    pl, ql = ph[l], q[l]
    o1 = _digit(_dot(pl, cij_p), EPS_DET)
    o2 = _digit(_dot(pl, cik_p), EPS_DET)
    o3 = _digit(_dot(pl, cjk_p), EPS_DET)
    d1 = _digit(_dot(ql, cij_q), EPS_DET)
    d2 = _digit(_dot(ql, cik_q), EPS_DET)
    d3 = _digit(_dot(ql, cjk_q), EPS_DET)
    case = (o_ijk >= 1) * 4 + (o1 >= 1) * 2 + (o2 >= 1)
    pj, pk, pl_ = POS[case, 0], POS[case, 1], POS[case, 2]
    code = (
        ttable[base + (o1 * 9 + o2 * 3 + o3) * 81 + d1 * 9 + d2 * 3 + d3]
        + pw[OPIDX[0, pj], pd[i, j]]
        + pw[OPIDX[0, pk], pd[i, k]]
        + pw[OPIDX[0, pl_], pd[i, l]]
        + pw[OPIDX[pj, pk], pd[j, k]]
        + pw[OPIDX[pj, pl_], pd[j, l]]
        + pw[OPIDX[pk, pl_], pd[k, l]]
    )
    return code, pj, pk, pl_


@njit(cache=True, nogil=True)
def list_subsets(ph, q, pd, pw, ttable, orig, i_values, nbr, n_nbr, seed_mix, threshold,
                 sample, capacity):
    """Every kept subset whose leftmost point is in ``i_values``, listed (the sparse
    form's input): (number kept, codes (k,), original point indices in canonical order
    (k, 4)), in the enumeration order of ``build_counts``; (-1, ...) when more than
    ``capacity`` are kept (call again with more).

    Candidates come from the adjacency bits also without a radius (then every pair is
    adjacent: the listed form is only built for histograms small enough), and the arrays
    are never grown in the loop: a flag or a reassigned array in the innermost loop each
    cost a sixth of its time."""
    n = ph.shape[0]
    sub_codes = np.empty(capacity, np.int64)
    sub_labels = np.empty((capacity, 4), np.int32)
    adjw = adjacency_bits(nbr, n_nbr, n)
    cand = np.empty(n, np.int64)
    kept = 0
    for i in i_values:
        # every point of i's subsets is its neighbour: none lies past its last one
        w_last = (nbr[i, n_nbr[i] - 1] if n_nbr[i] > 0 else i) >> 6
        for a in range(n_nbr[i]):
            j = nbr[i, a]
            cij_p, cij_q = _cross(ph[i], ph[j]), _cross(q[i], q[j])
            for b in range(n_nbr[j]):
                k = nbr[j, b]
                if not (adjw[i, k >> 6] >> np.uint64(k & 63)) & np.uint64(1):
                    continue
                t = _triple(ph, q, i, j, k, cij_p, cij_q)
                for c in range(_candidates(cand, nbr, n_nbr, adjw, True, i, j, k, w_last)):
                    l = cand[c]
                    if sample and not keep_subset(
                        orig[i], orig[j], orig[k], orig[l], seed_mix, threshold
                    ):
                        continue
                    if kept == capacity:
                        return -1, sub_codes[:0], sub_labels[:0]
                    code, pj, pk, pl_ = _code(ph, q, pd, pw, ttable, i, j, k, l, cij_p,
                                              cij_q, t)
                    sub_codes[kept] = code
                    sub_labels[kept, 0] = orig[i]
                    sub_labels[kept, pj] = orig[j]
                    sub_labels[kept, pk] = orig[k]
                    sub_labels[kept, pl_] = orig[l]
                    kept += 1
    return kept, sub_codes[:kept], sub_labels[:kept]


@njit(cache=True, nogil=True)
def build_counts(
    ph, q, pd, pw, ttable, orig, i_values, nbr, n_nbr, adj, use_radius, seed_mix, threshold,
    sample, capacity, listing, list_capacity,
):
    """Histogram of the subsets whose leftmost point is in ``i_values``.

    ``pd``/``pw``: pair_digits and pair_weights. ``nbr[x, :n_nbr[x]]`` lists the points
    of higher rank that may share a subset with x (all of them, or those within the
    locality radius; then ``adj`` is the full relation).

    Returns (codes (m,) int64 in first-seen order, counts (n, m, 4) int32 with rows by
    original point index ``orig[rank]``, number of subsets kept, and when ``listing``
    instead of counting (``list_subsets``; codes and counts empty): every kept subset's
    code (k,) and original point indices in canonical order (k, 4)).
    """
    n = ph.shape[0]
    if listing:
        kept, sub_codes, sub_labels = -1, np.empty(0, np.int64), np.empty((0, 4), np.int32)
        while kept < 0:
            kept, sub_codes, sub_labels = list_subsets(
                ph, q, pd, pw, ttable, orig, i_values, nbr, n_nbr, seed_mix, threshold,
                sample, list_capacity)
            list_capacity = 2 * list_capacity + 1024
        return (np.empty(0, np.int64), np.zeros((n, 0, 4), np.int32), kept, sub_codes,
                sub_labels)
    bits = 12
    while (1 << bits) < 2 * capacity:
        bits += 1
    keys = np.full(1 << bits, -1, np.int64)
    vals = np.zeros(1 << bits, np.int64)
    codes = np.empty(capacity, np.int64)
    counts = np.zeros((n, capacity * 4), np.int32)
    # Scattered increments are the bottleneck: they are buffered per point and flushed a
    # row at a time (rows are indexed by the original point index, so no reordering later).
    buf = np.empty((n, _FLUSH), np.int32)
    fill = np.zeros(n, np.int64)
    adjw = adjacency_bits(nbr, n_nbr, n) if use_radius else np.zeros((1, 1), np.uint64)
    cand = np.empty(n, np.int64)
    m = 0
    kept = 0
    # the enumeration of list_subsets, kept apart from it: one loop serving both with a
    # listing flag made the listing (the sampled frames' path) a third slower
    for i in i_values:
        w_last = (nbr[i, n_nbr[i] - 1] if n_nbr[i] > 0 else i) >> 6
        for a in range(n_nbr[i]):
            j = nbr[i, a]
            cij_p, cij_q = _cross(ph[i], ph[j]), _cross(q[i], q[j])
            for b in range(n_nbr[j]):
                k = nbr[j, b]
                if use_radius and not adj[i, k]:
                    continue
                t = _triple(ph, q, i, j, k, cij_p, cij_q)
                for c in range(_candidates(cand, nbr, n_nbr, adjw, use_radius, i, j, k,
                                           w_last)):
                    l = cand[c]
                    if sample and not keep_subset(
                        orig[i], orig[j], orig[k], orig[l], seed_mix, threshold
                    ):
                        continue
                    code, pj, pk, pl_ = _code(ph, q, pd, pw, ttable, i, j, k, l, cij_p,
                                              cij_q, t)
                    # open-addressing lookup of the column of this code
                    mask = (1 << bits) - 1
                    h = np.int64((np.uint64(code) * _GOLDEN) >> np.uint64(64 - bits))
                    while keys[h] >= 0 and keys[h] != code:
                        h = (h + 1) & mask
                    if keys[h] < 0:
                        if 4 * m == counts.shape[1]:
                            grown = np.zeros((n, 8 * m), np.int32)
                            grown[:, : 4 * m] = counts
                            counts = grown
                            more = np.empty(2 * m, np.int64)
                            more[:m] = codes
                            codes = more
                        keys[h] = code
                        vals[h] = m
                        codes[m] = code
                        col = m
                        m += 1
                        if 2 * m > (1 << bits):
                            bits += 1
                            keys, vals = _rehash(keys, vals, bits)
                    else:
                        col = vals[h]
                    for x, e in ((i, 4 * col), (j, 4 * col + pj), (k, 4 * col + pk),
                                 (l, 4 * col + pl_)):
                        f = fill[x]
                        buf[x, f] = e
                        if f + 1 == _FLUSH:
                            _flush_row(counts, buf, x, orig[x], _FLUSH)
                            fill[x] = 0
                        else:
                            fill[x] = f + 1
                    kept += 1
    for x in range(n):
        _flush_row(counts, buf, x, orig[x], fill[x])
    counts_out = np.ascontiguousarray(counts[:, : 4 * m]).reshape(n, m, 4)
    return codes[:m], counts_out, kept, np.empty(0, np.int64), np.empty((0, 4), np.int32)


@njit(cache=True, inline="always")
def _flush_row(counts, buf, x, row_index, count):
    row = counts[row_index]
    for e in range(count):
        row[buf[x, e]] += 1


@njit(cache=True, nogil=True)
def sparse_votes(a_ptr, a_rows, a_vals, n_a, to_a, b_ptr, b_rows, b_vals, n_b):
    """V^T (n_b, n_a) float64 from H_A and H_B both by column (CSC: ptr, rows, vals);
    ``to_a[t]`` is the type index in A of B's type t, or -1.

    V[a, b] = sum over (type, position) of H_A[a, .] H_B[b, .]: type by type, every stored
    count of B's column meets the counts of A's column of the same type and position (sums
    of integers: exact in any order). A type A lacks costs one lookup, not one per count."""
    out = np.zeros((n_b, n_a), np.float64)
    for c in range(len(to_a)):
        t = to_a[c]
        if t < 0:
            continue
        for r in range(4):
            lo, hi = a_ptr[4 * t + r], a_ptr[4 * t + r + 1]
            if lo == hi:
                continue
            for e in range(b_ptr[4 * c + r], b_ptr[4 * c + r + 1]):
                row = out[b_rows[e]]
                v = b_vals[e]
                for f in range(lo, hi):
                    row[a_rows[f]] += a_vals[f] * v
    return out


@njit(cache=True, nogil=True)
def listed_csc(sub_codes, labels, n):
    """H in CSC form from listed subsets (code (k,), point of each canonical position
    (k, 4)): (distinct codes (m,) in first-seen order, indptr (4 m + 1,), row indices,
    data), column 4 c + r for code index c and position r, duplicates summed (one stored
    value per row and column; rows in first-seen order within a column, not sorted).

    No sort: codes get their column from a hash table, entries are bucketed by column, and
    a column's repeated rows are found through a per-row mark (n entries, so it stays in
    the fastest cache)."""
    k = len(sub_codes)
    bits = 12
    while (1 << bits) < 2 * k + 2:
        bits += 1
    mask = (1 << bits) - 1
    keys = np.full(1 << bits, -1, np.int64)
    vals = np.zeros(1 << bits, np.int32)
    codes = np.empty(k, np.int64)
    col_of = np.empty(k, np.int32)
    m = 0
    for s in range(k):
        code = sub_codes[s]
        h = np.int64((np.uint64(code) * _GOLDEN) >> np.uint64(64 - bits))
        while keys[h] >= 0 and keys[h] != code:
            h = (h + 1) & mask
        if keys[h] < 0:
            keys[h] = code
            vals[h] = m
            codes[m] = code
            m += 1
        col_of[s] = vals[h]
    # bucket the 4 k (column, row) entries by column
    ptr = np.zeros(4 * m + 1, np.int64)
    for s in range(k):
        for r in range(4):
            ptr[4 * col_of[s] + r + 1] += 1
    for c in range(4 * m):
        ptr[c + 1] += ptr[c]
    rows = np.empty(4 * k, np.int32)
    fill = ptr[:-1].copy()
    for s in range(k):
        for r in range(4):
            c = 4 * col_of[s] + r
            rows[fill[c]] = labels[s, r]
            fill[c] += 1
    # per column: one stored value per row, counted
    mark = np.full(n, -1, np.int64)
    where = np.empty(n, np.int64)
    indptr = np.zeros(4 * m + 1, np.int32)
    indices = np.empty(4 * k, np.int32)
    data = np.empty(4 * k, np.float64)
    e = 0
    for c in range(4 * m):
        for x in range(ptr[c], ptr[c + 1]):
            row = rows[x]
            if mark[row] != c:
                mark[row] = c
                where[row] = e
                indices[e] = row
                data[e] = 1.0
                e += 1
            else:
                data[where[row]] += 1.0
        indptr[c + 1] = e
    return codes[:m], indptr, indices[:e], data[:e]


@njit(cache=True, nogil=True)
def code_table(codes):
    """Open-addressing table code -> index of ``codes`` (distinct): (keys, values)."""
    bits = 4
    while (1 << bits) < 2 * len(codes) + 2:
        bits += 1
    mask = (1 << bits) - 1
    keys = np.full(1 << bits, -1, np.int64)
    vals = np.zeros(1 << bits, np.int64)
    for i in range(len(codes)):
        h = np.int64((np.uint64(codes[i]) * _GOLDEN) >> np.uint64(64 - bits))
        while keys[h] >= 0 and keys[h] != codes[i]:
            h = (h + 1) & mask
        keys[h] = codes[i]
        vals[h] = i
    return keys, vals


@njit(cache=True, nogil=True)
def look_up_codes(codes, keys, vals):
    """(m,) index of each code in the table's codes, or -1 where it has none."""
    bits = 0
    while (1 << bits) < len(keys):
        bits += 1
    mask = len(keys) - 1
    out = np.full(len(codes), -1, np.int64)
    for i in range(len(codes)):
        h = np.int64((np.uint64(codes[i]) * _GOLDEN) >> np.uint64(64 - bits))
        while keys[h] >= 0:
            if keys[h] == codes[i]:
                out[i] = vals[h]
                break
            h = (h + 1) & mask
    return out


@njit(cache=True, nogil=True)
def local_neighbours(pts, radius):
    """For points sorted by x: (nbr (n, w), n_nbr (n,), adj (n, n) bool) with
    ``nbr[x, :n_nbr[x]]`` the higher-rank points within ``radius`` of x (rank order) and
    ``adj`` the full relation (d^2 <= radius^2, the diagonal included)."""
    n = pts.shape[0]
    r2 = radius * radius
    reach = radius * (1.0 + 1e-9)  # beyond this x distance no pair can be within radius
    adj = np.zeros((n, n), np.bool_)
    n_nbr = np.zeros(n, np.int64)
    for x in range(n):
        adj[x, x] = True
        for y in range(x + 1, n):
            dx = pts[y, 0] - pts[x, 0]
            if dx > reach:
                break
            dy = pts[y, 1] - pts[x, 1]
            if dx * dx + dy * dy <= r2:
                adj[x, y] = True
                adj[y, x] = True
                n_nbr[x] += 1
    width = 1
    for x in range(n):
        width = max(width, n_nbr[x])
    nbr = np.zeros((n, width), np.int64)
    for x in range(n):
        f = 0
        for y in range(x + 1, n):
            if adj[x, y]:
                nbr[x, f] = y
                f += 1
            elif pts[y, 0] - pts[x, 0] > reach:
                break
    return nbr, n_nbr, adj
