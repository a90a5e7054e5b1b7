"""Learning the chain prior's and the observation model's parameters from ground truth.

The paper left "can the parameters be learnt systematically?" open. They can, from
labelled sequences:

- sigma_k, delta_k: spread of link k's length (relative to the matched key frame's, scaled
  by the region size) and angle (about the key frame's) between a frame's true joints and
  the key frame chosen for it. Robust spreads (1.4826 x median absolute deviation), so that
  a few mislabelled frames do not inflate them.
- gamma, rho: the transferred estimates' errors e = y - truth (in box heights) fitted by
  expectation-maximisation to (1 - rho) N(0, gamma^2 I) + rho Uniform(A).

Sources are rendered or labelled videos run through the pipeline (true joints, chosen key
frames and transferred estimates) and real Penn Action stroke trajectories (links only:
each frame against the nearest of four key poses taken from the same stroke).
"""

from __future__ import annotations

import numpy as np

from ..model import Skeleton

MAD = 1.4826


def robust_sd(values: np.ndarray) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) < 2:
        return float("nan")
    return float(MAD * np.median(np.abs(v - np.median(v))))


def link_residuals(truth: np.ndarray, reference: np.ndarray, scale: np.ndarray,
                   skeleton: Skeleton) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per child joint: relative length residuals and wrapped angle residuals (radians).

    truth, reference: (N, J, 3) true joints of the frames and of their key frames;
    scale: (N,) frame size / key frame size.
    """
    out = {}
    for k, p in enumerate(skeleton.parents):
        if p < 0:
            continue
        ok = (truth[:, k, 2] > 0) & (truth[:, p, 2] > 0) & (reference[:, k, 2] > 0) & (
            reference[:, p, 2] > 0)
        d_t = truth[ok, k, :2] - truth[ok, p, :2]
        d_r = reference[ok, k, :2] - reference[ok, p, :2]
        l_r = np.hypot(*d_r.T) * scale[ok]
        good = l_r > 1.0
        rel = np.hypot(*d_t.T)[good] / l_r[good] - 1.0
        ang = np.arctan2(d_t[:, 1], d_t[:, 0]) - np.arctan2(d_r[:, 1], d_r[:, 0])
        ang = (ang[good] + np.pi) % (2 * np.pi) - np.pi
        out[skeleton.joints[k]] = (rel, ang)
    return out


def fit_outlier_mixture(errors: np.ndarray, area: float, iterations: int = 100):
    """(gamma, rho) of (1 - rho) N(0, gamma^2 I) + rho / area fitted to 2D errors (n, 2)."""
    e2 = np.sum(np.asarray(errors, dtype=np.float64) ** 2, axis=1)
    e2 = e2[np.isfinite(e2)]
    if len(e2) < 10:
        raise ValueError(f"fitting gamma and rho needs at least 10 errors, got {len(e2)}")
    gamma2, rho = float(np.median(e2)) / 1.386 + 1e-12, 0.1  # median of chi2(2) = 1.386
    for _ in range(iterations):
        inlier = (1 - rho) * np.exp(-0.5 * e2 / gamma2) / (2 * np.pi * gamma2)
        r = inlier / (inlier + rho / area)
        gamma2 = float(np.sum(r * e2) / (2 * max(np.sum(r), 1e-12))) + 1e-12
        rho = float(np.clip(1 - np.mean(r), 1e-4, 0.9))
    return float(np.sqrt(gamma2)), rho


def nearest_key_poses(joints: np.ndarray, key_frames) -> np.ndarray:
    """(N,) index into key_frames of each frame's nearest key pose (mean joint distance
    after aligning the poses' centroids)."""
    keys = joints[list(key_frames), :, :2]
    pts = joints[:, :, :2]
    a = pts - np.nanmean(pts, axis=1, keepdims=True)
    b = keys - np.nanmean(keys, axis=1, keepdims=True)
    d = np.nanmean(np.linalg.norm(a[:, None] - b[None], axis=3), axis=2)
    return np.asarray(key_frames)[np.argmin(d, axis=1)]


def stroke_key_frames(n: int, phases=(0.0, 1 / 3, 2 / 3, 1.0)) -> list[int]:
    return [int(round(f * (n - 1))) for f in phases]


def summarise_links(residuals: list[dict]) -> tuple[dict[str, float], dict[str, float], dict]:
    """Pooled per-joint sigma (relative) and delta (rad), and the counts behind them."""
    names = sorted({k for r in residuals for k in r})
    sigma, delta, counts = {}, {}, {}
    for name in names:
        rel = np.concatenate([r[name][0] for r in residuals if name in r])
        ang = np.concatenate([r[name][1] for r in residuals if name in r])
        if len(rel) < 10:
            continue
        sigma[name] = round(max(robust_sd(rel), 0.02), 4)
        delta[name] = round(max(robust_sd(ang), 0.02), 4)
        counts[name] = int(len(rel))
    return sigma, delta, counts
