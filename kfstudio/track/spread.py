"""How far a matched joint is likely off: its spread about the truth from the matcher's own
evidence, which the temporal fusion takes as the observation's spread.

A Student-t model of the joint's error (x the region's height) whose log variance is linear
in what the matcher knows at the frame and joint:
    1, log confidence (the transfer's, after the chain prior and the fit),
    log(1 + agreeing pairs) of the chosen key frame,
    log(0.02 + distance between the joints of the half's two best key frames),
    the chosen key frame's distance against its own curve ((d - min) / (median - min), <= 3).
The coefficients are fitted on tuning clips by ``benchmarks/fusion_fit.py``; before it the
spread was a fixed 0.10 x height / sqrt(confidence), which trusted a matched joint as much
where two key frames disagreed on it as where fifty pairs agreed.
"""

from __future__ import annotations

import numpy as np

from ..model import Library
from .fit import keyframe_pairs
from .keyframes import half_joints

N_FEATURES = 5


def matched_features(distances: np.ndarray, own_costs: np.ndarray, n_edges: np.ndarray,
                     transferred: np.ndarray, library: Library, chosen: np.ndarray,
                     halves: tuple[str, ...], joints: np.ndarray,
                     heights: np.ndarray) -> np.ndarray:
    """(N, J, N_FEATURES) the evidence above per frame and joint (zeros where no key frame
    was chosen).

    distances, own_costs: (N, K); n_edges: (N, 2); transferred: (N, K, J, >=2) every key
    frame's transferred joints; chosen: (N, H) library index per half (-1: none); joints:
    (N, J, 4) the track's joints before the fusion; heights: (N,) px.
    """
    n, n_j = joints.shape[:2]
    out = np.zeros((n, n_j, N_FEATURES))
    out[:, :, 0] = 1.0
    out[:, :, 1] = np.log(np.clip(joints[:, :, 3], 0.01, 1.0))
    out[:, :, 3] = np.log(0.02)
    h = np.maximum(np.asarray(heights, np.float64), 1.0)
    d = np.asarray(distances, np.float64)
    rows = np.arange(n)
    for col, half in enumerate(halves):
        ids = list(half_joints(library.skeleton, half))
        idx = np.array([i for i, k in enumerate(library.keyframes) if k.half == half])
        ch = chosen[:, col]
        on = ch >= 0
        if not on.any() or len(idx) == 0:
            continue
        pairs = np.zeros(n)
        for c in np.unique(ch[on]):
            pairs[ch == c] = keyframe_pairs(own_costs, n_edges, library, int(c))[ch == c]
        out[:, ids, 2] = np.log1p(pairs)[:, None]
        c = np.where(on, ch, idx[0])
        curve = d[:, idx]
        finite = np.where(np.isfinite(curve), curve, np.nan)
        low, mid = np.nanmin(finite, axis=0), np.nanmedian(finite, axis=0)
        pos = np.searchsorted(idx, c)
        rel = (d[rows, c] - low[pos]) / np.maximum(mid[pos] - low[pos], 1e-6)
        out[:, ids, 4] = np.clip(np.nan_to_num(rel, nan=3.0, posinf=3.0), 0, 3)[:, None]
        if len(idx) > 1:
            others = np.where(idx[None] == c[:, None], np.inf, np.nan_to_num(curve, nan=np.inf))
            second = idx[np.argmin(others, axis=1)]
            a = np.asarray(transferred[rows, c][:, ids, :2], np.float64)
            b = np.asarray(transferred[rows, second][:, ids, :2], np.float64)
            gap = np.hypot(*(a - b).transpose(2, 0, 1)) / h[:, None]
            out[:, ids, 3] = np.log(0.02 + np.nan_to_num(gap, nan=1.0))
    return out


def matched_spread(features: np.ndarray, coefficients: tuple[float, ...]) -> np.ndarray:
    """(N, J) spread x the region's height: sd^2 = exp(features . coefficients)."""
    c = np.asarray(coefficients, np.float64)
    if features.shape[-1] != len(c):
        raise ValueError(f"{features.shape[-1]} features need as many coefficients, got {len(c)}")
    return np.exp(0.5 * features @ c)


def fit_log_variance(features: np.ndarray, errors: np.ndarray, nu: float = 3.0,
                     rising: tuple[int, ...] = ()) -> np.ndarray:
    """Coefficients c of the model sd^2 = exp(features . c) fitted to point errors by
    maximum likelihood, the 2-D error a Student-t with ``nu`` degrees of freedom (a few
    far-off joints do not set the spread of the rest).

    features: (M, F), column 0 all ones (the bias); errors: (M,) distances from the truth
    (in the unit the spread is wanted in, e.g. x the region's height); rising: the
    features whose coefficient may not be negative (a spread that must grow with them,
    such as a track's length, whatever the tuning clips' correlations say).
    """
    from scipy.optimize import minimize

    x = np.asarray(features, np.float64)
    e2 = np.asarray(errors, np.float64) ** 2 + 1e-8
    if x.ndim != 2 or e2.shape != (len(x),) or len(x) < x.shape[1]:
        raise ValueError(f"need (M, F) features and (M,) errors with M >= F, got "
                         f"{x.shape} and {e2.shape}")

    def nll(c):  # per 2-D point, up to constants: log s2 + (nu + 2)/2 log(1 + e2/(nu s2))
        ls = x @ c
        a = e2 / (nu * np.exp(ls))
        value = np.mean(ls + (nu + 2) / 2 * np.log1p(a))
        grad = x.T @ (1 - (nu + 2) / 2 * a / (1 + a)) / len(x)
        return value, grad

    c0 = np.zeros(x.shape[1])
    c0[0] = np.log(np.mean(e2) / 2)
    bounds = [(0.0, None) if i in rising else (None, None) for i in range(x.shape[1])]
    return minimize(nll, c0, jac=True, method="L-BFGS-B", bounds=bounds).x
