"""Correspondences from a score matrix and the matching distance (DESIGN section 4)."""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.optimize import linear_sum_assignment

ASSIGNMENTS = ("greedy", "optimal")
DISTANCES = ("translation", "similarity", "affine")


@njit(cache=True)
def _greedy_sorted(order, n_rows, n_cols, values):
    row_used = np.zeros(n_rows, np.bool_)
    col_used = np.zeros(n_cols, np.bool_)
    out = np.empty((min(n_rows, n_cols), 2), np.int64)
    m = 0
    for flat in order:
        if values[flat] <= 0 or m == len(out):
            break
        i, j = flat // n_cols, flat % n_cols
        if not row_used[i] and not col_used[j]:
            row_used[i] = True
            col_used[j] = True
            out[m, 0] = i
            out[m, 1] = j
            m += 1
    return out[:m]


def greedy_assignment(scores: np.ndarray) -> np.ndarray:
    """The paper's pass: largest entry, delete its row and column, repeat.

    Ties go to the first entry in row-major order; entries <= 0 (no evidence) never pair.
    Returns (k, 2) int64 index pairs (row, column).
    """
    flat = scores.ravel()
    order = np.argsort(-flat, kind="stable")
    return _greedy_sorted(order, scores.shape[0], scores.shape[1], flat)


def optimal_assignment(scores: np.ndarray) -> np.ndarray:
    """Maximum-total-score one-to-one assignment; pairs with score <= 0 are dropped."""
    rows, cols = linear_sum_assignment(scores, maximize=True)
    keep = scores[rows, cols] > 0
    return np.column_stack([rows[keep], cols[keep]]).astype(np.int64)


def assign(scores: np.ndarray, how: str) -> np.ndarray:
    if how == "greedy":
        return greedy_assignment(scores)
    if how == "optimal":
        return optimal_assignment(scores)
    raise ValueError(f"unknown assignment {how!r}; choose from {ASSIGNMENTS}")


def matching_distance(pa: np.ndarray, pb: np.ndarray, model: str = "translation"):
    """Residual of corresponding points after the best transform (eq. 2 of the paper).

    Args:
        pa, pb: (k, 2) float64 corresponding points.
        model: "translation" (the paper's: variance of the displacements), "similarity"
            (rotation, uniform scale, translation; Umeyama) or "affine" (least squares).

    Returns:
        (distance, transform) with distance = mean squared residual in px^2 and transform a
        (2, 3) matrix mapping a-points onto b-points.
    """
    if len(pa) == 0:
        return float("inf"), np.eye(2, 3)
    if model == "translation":
        t = (pb - pa).mean(axis=0)
        transform = np.column_stack([np.eye(2), t])
    elif model == "similarity":
        transform = _similarity(pa, pb)
    elif model == "affine":
        design = np.column_stack([pa, np.ones(len(pa))])
        sol, *_ = np.linalg.lstsq(design, pb, rcond=None)
        transform = sol.T
    else:
        raise ValueError(f"unknown distance model {model!r}; choose from {DISTANCES}")
    moved = pa @ transform[:, :2].T + transform[:, 2]
    return float(np.mean(np.sum((pb - moved) ** 2, axis=1))), transform


def _similarity(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    ma, mb = pa.mean(axis=0), pb.mean(axis=0)
    a, b = pa - ma, pb - mb
    var_a = np.mean(np.sum(a * a, axis=1))
    if var_a == 0:
        return np.column_stack([np.eye(2), mb - ma])
    u, s, vt = np.linalg.svd(b.T @ a / len(pa))
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot = u @ d @ vt
    scale = np.trace(np.diag(s) @ d) / var_a
    return np.column_stack([scale * rot, mb - scale * rot @ ma])
