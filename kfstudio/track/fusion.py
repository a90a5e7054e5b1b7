"""Estimates fused over time: a Kalman/RTS smoother of series whose step-to-step motion is
measured (optical flow) and whose positions are observed with known variances.

Model, per series (independent coordinates; a joint is two series, a box four):
    x[t+1] = x[t] + u[t] + w[t],   w[t] ~ N(0, Q[t])     (measured motion, e.g. flow)
    y[t]   = x[t] + v[t],          v[t] ~ N(0, R[t])     (R = inf: not observed)
The smoothed mean is the minimiser of
    sum_t (x[t] - y[t])^2 / R[t] + sum_t (x[t+1] - x[t] - u[t])^2 / Q[t]
(plus a diffuse prior), and the smoothed variance is the diagonal of the inverse Hessian;
``smooth_reference`` solves exactly that dense system and the tests compare the two.

This is the forward-backward fusion the region and joint trackers need: the forward filter
carries every anchor to the frames after it, the backward pass carries it to the frames
before, and the two meet weighted by their variances, so an anchor (a key frame: tiny R)
fixes its frame and an error of the flow never outlives the next anchor.
``robust_smooth`` reweights observations by a Student-t (iteratively reweighted) so that a
matcher's outlier on one frame is pulled back by the frames around it instead of pulling
them.
"""

from __future__ import annotations

import numpy as np

PRIOR_VAR = 1e8  # diffuse start (px^2): a series is pinned by its observations only
NU = 3.0  # Student-t degrees of freedom of the robust observation model


def _check(y: np.ndarray, r: np.ndarray, u: np.ndarray, q: np.ndarray):
    y, r = np.asarray(y, np.float64), np.asarray(r, np.float64)
    u, q = np.asarray(u, np.float64), np.asarray(q, np.float64)
    if y.ndim != 2 or r.shape != y.shape:
        raise ValueError(f"observations and their variances must be (N, D) alike, got "
                         f"{y.shape} and {r.shape}")
    n, d = y.shape
    if n == 0:
        raise ValueError("smoothing needs at least one frame")
    if u.shape != (n - 1, d) or q.shape != (n - 1, d):
        raise ValueError(f"motions and their variances must be ({n - 1}, {d}), got {u.shape} "
                         f"and {q.shape}")
    if np.any(r <= 0) or np.any(q <= 0) or np.isnan(r).any() or np.isnan(q).any():
        raise ValueError("variances must be positive (inf: not observed)")
    bad = ~np.isfinite(y) & np.isfinite(r)
    if bad.any():
        raise ValueError("an observation with a finite variance is not finite")
    if not np.all(np.isfinite(u)) or not np.all(np.isfinite(q)):
        raise ValueError("motions and their variances must be finite")
    return y, r, u, q


def smooth(y, r, u, q, prior_var: float = PRIOR_VAR) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed means and variances (N, D) of the model above (RTS, O(N D)).

    y, r: (N, D) observations and their variances (inf: no observation; y is then ignored).
    u, q: (N - 1, D) measured motion from t to t + 1 and its variance.
    """
    y, r, u, q = _check(y, r, u, q)
    n, d = y.shape
    m_f = np.empty((n, d))
    p_f = np.empty((n, d))
    m_p = np.empty((n, d))
    p_p = np.empty((n, d))
    m, p = np.zeros(d), np.full(d, float(prior_var))
    for t in range(n):
        if t > 0:
            m, p = m + u[t - 1], p + q[t - 1]
        m_p[t], p_p[t] = m, p
        seen = np.isfinite(r[t])
        k = np.where(seen, p / (p + np.where(seen, r[t], 1.0)), 0.0)
        m = m + k * np.where(seen, y[t] - m, 0.0)
        p = (1.0 - k) * p
        m_f[t], p_f[t] = m, p
    m_s, p_s = m_f.copy(), p_f.copy()
    for t in range(n - 2, -1, -1):
        g = p_f[t] / p_p[t + 1]
        m_s[t] = m_f[t] + g * (m_s[t + 1] - m_p[t + 1])
        p_s[t] = p_f[t] + g * g * (p_s[t + 1] - p_p[t + 1])
    return m_s, p_s


def smooth_reference(y, r, u, q, prior_var: float = PRIOR_VAR):
    """The same as ``smooth`` by solving the dense normal equations (slow, obviously right):
    for tests only."""
    return smooth_reference_many([y], [r], u, q, prior_var)


def smooth_reference_many(ys, rs, u, q, prior_var: float = PRIOR_VAR):
    """``smooth_reference`` with several observation sets, each observation its own term of
    the normal equations (the check of ``combined``): for tests only."""
    checked = [_check(y, r, u, q) for y, r in zip(ys, rs, strict=True)]
    ys, rs = [c[0] for c in checked], [c[1] for c in checked]
    u, q = checked[0][2], checked[0][3]
    n, d = ys[0].shape
    means, variances = np.empty((n, d)), np.empty((n, d))
    for c in range(d):
        a = np.zeros((n, n))
        b = np.zeros(n)
        a[0, 0] += 1.0 / prior_var  # prior mean 0
        for y, r in zip(ys, rs, strict=True):
            for t in range(n):
                if np.isfinite(r[t, c]):
                    a[t, t] += 1.0 / r[t, c]
                    b[t] += y[t, c] / r[t, c]
        for t in range(n - 1):
            w = 1.0 / q[t, c]
            a[t, t] += w
            a[t + 1, t + 1] += w
            a[t, t + 1] -= w
            a[t + 1, t] -= w
            b[t + 1] += w * u[t, c]
            b[t] -= w * u[t, c]
        inv = np.linalg.inv(a)
        means[:, c] = inv @ b
        variances[:, c] = np.diag(inv)
    return means, variances


def combined(ys, rs) -> tuple[np.ndarray, np.ndarray]:
    """Several observations of each value as one: the precision-weighted mean and the
    variance 1 / (sum of precisions) (inf where none observes). For Gaussian observations
    the smoother's result is the same as with every observation apart."""
    prec = sum(np.where(np.isfinite(r), 1.0 / np.where(np.isfinite(r), r, 1.0), 0.0)
               for r in rs)
    num = sum(np.where(np.isfinite(r), y / np.where(np.isfinite(r), r, 1.0), 0.0)
              for y, r in zip(ys, rs, strict=True))
    seen = prec > 0
    return (np.where(seen, num / np.where(seen, prec, 1.0), 0.0),
            np.where(seen, 1.0 / np.where(seen, prec, 1.0), np.inf))


def robust_smooth(y, r, u, q, *, fixed=None, iterations: int = 6, nu: float = NU,
                  groups: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``smooth`` with Student-t observations, by iterative reweighting.

    fixed: (N, D) bool, observations never down-weighted (key frames, the user's).
    groups: consecutive columns that form one point (2 for x, y): they share one weight,
        from their joint squared residual.
    Returns means, variances and the final weights (N, D) in (0, 1] (1: trusted as given).
    """
    m, p, weights = robust_smooth_many([y], [r], u, q, fixed=[fixed], iterations=iterations,
                                       nu=nu, groups=groups)
    return m, p, weights[0]


def robust_smooth_many(ys, rs, u, q, *, fixed=None, iterations: int = 6, nu: float = NU,
                       groups: int = 1):
    """``robust_smooth`` with several observation sets (lists of (N, D) means and
    variances, e.g. a matcher's estimates and motion tracks from anchors), each observation
    reweighted on its own against the smoothed path, so that where two sets disagree the
    one the neighbouring frames do not support loses.

    fixed: a list of (N, D) bool or None per set. Returns means, variances and the list of
    final weights per set.
    """
    if not ys or len(ys) != len(rs):
        raise ValueError(f"need one variance array per observation set, got {len(ys)} and "
                         f"{len(rs)}")
    checked = [_check(y, r, u, q) for y, r in zip(ys, rs, strict=True)]
    ys, rs = [c[0] for c in checked], [c[1] for c in checked]
    u, q = checked[0][2], checked[0][3]
    n, d = ys[0].shape
    if any(y.shape != (n, d) for y in ys):
        raise ValueError("every observation set must be (N, D) alike")
    if d % groups:
        raise ValueError(f"{d} columns do not split into groups of {groups}")
    fixed = fixed or [None] * len(ys)
    fixed = [np.zeros((n, d), bool) if f is None else np.asarray(f, bool) for f in fixed]
    seen = [np.isfinite(r) for r in rs]
    y0 = [np.where(s, y, 0.0) for y, s in zip(ys, seen, strict=True)]
    weights = [np.ones((n, d)) for _ in ys]
    for _ in range(iterations):
        m, p = smooth(*combined(y0, [r / w for r, w in zip(rs, weights, strict=True)]), u, q)
        for i in range(len(ys)):
            # residual against the smoothed path, scaled by the observation's own spread
            # plus the path's uncertainty (the frame's neighbours' say)
            z2 = np.where(seen[i], (y0[i] - m) ** 2 / (np.where(seen[i], rs[i], 1.0) + p),
                          0.0)
            z2 = z2.reshape(n, d // groups, groups).sum(axis=2)
            w = np.minimum(np.repeat((nu + groups) / (nu + z2), groups, axis=1), 1.0)
            weights[i] = np.where(fixed[i] | ~seen[i], 1.0, np.maximum(w, 1e-6))
    m, p = smooth(*combined(y0, [r / w for r, w in zip(rs, weights, strict=True)]), u, q)
    return m, p, weights
