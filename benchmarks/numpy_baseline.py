"""The numpy sign-table baseline of DESIGN section 3 (about 1.7 M subsets/s there).

All 4-subsets at once in chunks: per-triple sign tables (orientation and line determinants)
and per-pair premultiplied digit tables, gathered with fancy indexing; H by np.add.at.
"""

from __future__ import annotations

import itertools

import numpy as np

from kfstudio.shape import _kernel
from kfstudio.shape.definition import EPS_ANGLE, EPS_DET, digit_weights, tangent_lines, wrap_angle


def subsets(n: int) -> np.ndarray:
    """All 4-subsets of range(n) as (C(n, 4), 4) int64 (setup, not timed)."""
    return np.array(list(itertools.combinations(range(n), 4)), dtype=np.int64)


def histogram_numpy(points: np.ndarray, angles: np.ndarray, combos: np.ndarray, chunk=500_000):
    """(codes, counts (n, m, 4)) like kfstudio.shape.type_histogram, rows by original index."""
    n = len(points)
    order = np.lexsort((np.arange(n), points[:, 1], points[:, 0]))
    pts, ang = points[order], angles[order]
    ph = np.column_stack([pts, np.ones(n)])
    q = tangent_lines(pts, ang)
    w = digit_weights(None)
    pair = _kernel.pair_tables(wrap_angle(ang), ph, q, w, EPS_ANGLE)
    ttable = _kernel.triple_table(w)
    tri_o = np.einsum("ia,jb,kc,abc->ijk", ph, ph, ph, _levi(), optimize=True)
    tri_l = np.einsum("ia,jb,kc,abc->ijk", q, q, q, _levi(), optimize=True)
    so = 1 + (tri_o > EPS_DET).astype(np.int64) - (tri_o < -EPS_DET)
    sl = 1 + (tri_l > EPS_DET).astype(np.int64) - (tri_l < -EPS_DET)
    all_codes = []
    for start in range(0, len(combos), chunk):
        i, j, k, l = combos[start : start + chunk].T
        do = [so[i, j, k], so[i, j, l], so[i, k, l], so[j, k, l]]
        dl = [sl[i, j, k], sl[i, j, l], sl[i, k, l], sl[j, k, l]]
        c = (do[0] >= 1) * 4 + (do[1] >= 1) * 2 + (do[2] >= 1)
        pj, pk, pl = _kernel.POS[c, 0], _kernel.POS[c, 1], _kernel.POS[c, 2]
        op = _kernel.OPIDX
        idx = (do[0] * 27 + do[1] * 9 + do[2] * 3 + do[3]) * 81 + dl[0] * 27 + dl[1] * 9 \
            + dl[2] * 3 + dl[3]
        code = (ttable[idx] + pair[op[0, pj], i, j] + pair[op[0, pk], i, k]
                + pair[op[0, pl], i, l] + pair[op[pj, pk], j, k] + pair[op[pj, pl], j, l]
                + pair[op[pk, pl], k, l])
        all_codes.append((code, i, j, k, l, pj, pk, pl))
    codes = np.unique(np.concatenate([a[0] for a in all_codes]))
    counts = np.zeros((n, len(codes), 4), np.int32)
    for code, i, j, k, l, pj, pk, pl in all_codes:
        col = np.searchsorted(codes, code)
        for x, pos in ((i, 0), (j, pj), (k, pk), (l, pl)):
            np.add.at(counts, (order[x], col, pos), 1)
    return codes, counts


def _levi():
    """The 3x3x3 cross product tensor so that einsum gives p_i . (p_j x p_k)."""
    e = np.zeros((3, 3, 3))
    for a, b, c in itertools.permutations(range(3)):
        e[a, b, c] = np.linalg.det(np.eye(3)[[a, b, c]])
    return e
