"""The voting matrix V = H_A H_B^T and its normalisations (DESIGN section 3)."""

from __future__ import annotations

import numpy as np

from . import _kernel
from .histogram import TypeHistogram

NORMALISATIONS = ("raw", "rowcol", "cosine")
_CHUNK = 4096  # common types per product block: bounds the dense copies to a few MB


def vote_matrix(ha: TypeHistogram, hb: TypeHistogram, *, dtype=np.float64) -> np.ndarray:
    """V (n_a, n_b) = H_A H_B^T over the types both histograms have.

    In float64 every entry is exact (integers below 2^53); float32 is faster and fine for
    sampled histograms.
    """
    if ha.parts != hb.parts:
        raise ValueError(f"histograms use different type parts: {ha.parts} vs {hb.parts}")
    if ha.dense is None or hb.dense is None:
        a, b = ha.csc(), hb.csc()
        to_a = _kernel.look_up_codes(hb.codes, *ha.code_table())
        votes_t = _kernel.sparse_votes(a.indptr, a.indices, a.data, ha.n_points, to_a,
                                       b.indptr, b.indices, b.data, hb.n_points)
        return np.ascontiguousarray(votes_t.T, dtype=dtype)
    _, ia, ib = np.intersect1d(ha.codes, hb.codes, assume_unique=True, return_indices=True)
    ta, tb = ha.by_type(dtype), hb.by_type(dtype)
    votes = np.zeros((ha.n_points, hb.n_points), dtype=dtype)
    for start in range(0, len(ia), _CHUNK):
        a = ta[ia[start : start + _CHUNK]].reshape(-1, ha.n_points)
        b = tb[ib[start : start + _CHUNK]].reshape(-1, hb.n_points)
        votes += a.T @ b
    return votes


def vote_matrix_scipy(ha: TypeHistogram, hb: TypeHistogram) -> np.ndarray:
    """V by scipy's sparse product over the shared types' columns (the slow check of the
    sparse kernel in ``vote_matrix``)."""
    _, ia, ib = np.intersect1d(ha.codes, hb.codes, assume_unique=True, return_indices=True)
    cols_a = (ia[:, None] * 4 + np.arange(4)).ravel()
    cols_b = (ib[:, None] * 4 + np.arange(4)).ravel()
    return np.asarray((ha.csr()[:, cols_a] @ hb.csr()[:, cols_b].T).toarray(), np.float64)


def normalise_votes(
    votes: np.ndarray, how: str, ha: TypeHistogram | None = None, hb: TypeHistogram | None = None
) -> np.ndarray:
    """Normalised votes.

    - "raw": V itself (the paper).
    - "rowcol": V_ij / sqrt(r_i c_j) with r, c the row and column sums of V, which removes
      the advantage of points that vote a lot everywhere.
    - "cosine": V_ij / (|H_A,i| |H_B,j|), the cosine similarity of the two rows of H (needs
      the histograms); 1 means identical type profiles.
    """
    if how == "raw":
        return votes
    if how == "rowcol":
        r = votes.sum(axis=1, keepdims=True)
        c = votes.sum(axis=0, keepdims=True)
        return votes / np.sqrt(np.maximum(r, 1e-300) * np.maximum(c, 1e-300))
    if how == "cosine":
        if ha is None or hb is None:
            raise ValueError("cosine normalisation needs both histograms")
        na, nb = ha.row_norms(), hb.row_norms()
        return votes / np.maximum(np.outer(na, nb), 1e-300)
    raise ValueError(f"unknown normalisation {how!r}; choose from {NORMALISATIONS}")
