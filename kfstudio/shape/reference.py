"""Slow reference implementations written straight from the definition (DESIGN section 2-4).

They exist to check the fast kernels in the tests; never use them on real frames.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import Counter, defaultdict

import numpy as np

from .definition import (
    EPS_ANGLE,
    EPS_DET,
    ORDERED_PAIRS,
    PAIRS,
    TRIPLES,
    normalise_parts,
    tangent_lines,
    wrap_angle,
)


def _sign(value: float, eps: float) -> int:
    return 0 if abs(value) <= eps else (1 if value > 0 else -1)


def canonical_order_reference(points: np.ndarray) -> list[int]:
    """Indices of 4 points in canonical label order (leftmost first, then CCW from it).

    Ties: leftmost by smallest x, then smallest y, then index. Around label 1 the sort is by
    angle (atan2); two points are tied when det[p1 p_j p_k] is within EPS_DET (the same eps
    as the type's signs, so the labelling and the digits agree), and then the nearer comes
    first, then the lower index. A point coinciding with label 1 is nearest of all.
    """
    idx = sorted(range(4), key=lambda i: (points[i, 0], points[i, 1], i))
    first = points[idx[0]]

    def compare(i: int, j: int) -> int:
        di, dj = points[i] - first, points[j] - first
        det = di[0] * dj[1] - di[1] * dj[0]
        if abs(det) > EPS_DET and np.any(di) and np.any(dj):
            # "counter-clockwise" is algebraic: increasing atan2(dy, dx), i.e. det > 0
            return -1 if math.atan2(di[1], di[0]) < math.atan2(dj[1], dj[0]) else 1
        ri, rj = math.hypot(*di), math.hypot(*dj)
        if ri != rj:
            return -1 if ri < rj else 1
        return -1 if i < j else 1

    return [idx[0], *sorted(idx[1:], key=functools.cmp_to_key(compare))]


def order_type_reference(points, angles, parts=None) -> int:
    """Type code of one 4-subset, from the definition, with np.linalg.det."""
    points = np.asarray(points, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    parts = normalise_parts(parts)
    order = canonical_order_reference(points)
    p = points[order]
    psi = wrap_angle(angles[order])
    ph = np.column_stack([p, np.ones(4)])
    q = tangent_lines(p, angles[order])
    digits: list[int] = []
    if "points" in parts:
        digits += [_sign(np.linalg.det(ph[list(t)]), EPS_DET) for t in TRIPLES]
    if "directions" in parts:
        digits += [_sign(psi[i] - psi[j], EPS_ANGLE) for i, j in PAIRS]
    if "sides" in parts:
        digits += [_sign(float(q[j] @ ph[i]), EPS_DET) for i, j in ORDERED_PAIRS]
    if "lines" in parts:
        digits += [_sign(np.linalg.det(q[list(t)]), EPS_DET) for t in TRIPLES]
    code = 0
    for d in digits:
        code = code * 3 + (d + 1)
    return code


def typed_subsets_reference(points, angles, parts=None):
    """Yield (code, canonical index 4-tuple) for every 4-subset."""
    points = np.asarray(points, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    for combo in itertools.combinations(range(len(points)), 4):
        sub = list(combo)
        order = canonical_order_reference(points[sub])
        code = order_type_reference(points[sub], angles[sub], parts)
        yield code, tuple(sub[o] for o in order)


def histogram_reference(points, angles, parts=None) -> dict[tuple[int, int], Counter]:
    """H as {(code, position): Counter(point -> count)}."""
    hist: dict[tuple[int, int], Counter] = defaultdict(Counter)
    for code, labels in typed_subsets_reference(points, angles, parts):
        for r, i in enumerate(labels):
            hist[(code, r)][i] += 1
    return hist


def vote_matrix_reference(a_points, a_angles, b_points, b_angles, parts=None) -> np.ndarray:
    """Brute-force voting: every equal-type pair of 4-subsets votes for its 4 point pairs."""
    by_code: dict[int, list[tuple[int, ...]]] = defaultdict(list)
    for code, labels in typed_subsets_reference(b_points, b_angles, parts):
        by_code[code].append(labels)
    votes = np.zeros((len(a_points), len(b_points)), dtype=np.int64)
    for code, la in typed_subsets_reference(a_points, a_angles, parts):
        for lb in by_code.get(code, ()):
            for r in range(4):
                votes[la[r], lb[r]] += 1
    return votes


def greedy_reference(votes: np.ndarray) -> list[tuple[int, int]]:
    """The paper's greedy pass: largest entry, delete its row and column, repeat.

    Ties go to the first entry in row-major order.
    """
    v = np.array(votes, dtype=np.float64)
    pairs = []
    while v.size and np.max(v) > 0:
        i, j = np.unravel_index(int(np.argmax(v)), v.shape)
        pairs.append((int(i), int(j)))
        v[i, :] = -np.inf
        v[:, j] = -np.inf
    return pairs
