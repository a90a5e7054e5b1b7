"""Action recognition from distance curves (paper section 3)."""

from __future__ import annotations

import numpy as np
from scipy.signal import find_peaks

PROMINENCE = 0.3  # x the curve's spread (90th - 10th percentile)


def finite_curve(curve: np.ndarray) -> np.ndarray:
    """The curve with non-finite entries (no match) replaced by its largest finite value."""
    c = np.asarray(curve, dtype=np.float64)
    ok = np.isfinite(c)
    if not ok.any():
        return np.zeros_like(c)
    out = c.copy()
    out[~ok] = c[ok].max()
    return out


def find_minima(curve: np.ndarray, *, min_separation: int = 10,
                prominence: float = PROMINENCE) -> np.ndarray:
    """Local minima of a distance curve that stand out: the detections.

    A minimum must be at least ``min_separation`` frames from a deeper one and rise at least
    ``prominence`` x (p90 - p10 of the curve) above both neighbouring ridges (the
    topographic prominence of scipy.signal.find_peaks on the negated curve).
    """
    c = finite_curve(curve)
    if len(c) < 3:
        return np.zeros(0, np.int64)
    spread = float(np.percentile(c, 90) - np.percentile(c, 10))
    if spread <= 0:
        return np.zeros(0, np.int64)
    peaks, _ = find_peaks(-c, distance=max(int(min_separation), 1), prominence=prominence * spread)
    return peaks.astype(np.int64)


def stroke_length(frames: list[int]) -> int:
    """Default minimum separation of repeats from the key frames' frame indices (one stroke):
    twice the span from the first to the last key frame, at least 10 frames."""
    if len(frames) < 2:
        return 10
    return max(10, 2 * (max(frames) - min(frames)))


def score_detections(found, truth, tolerance: int = 3) -> dict:
    """Precision, recall and F1 of detections against true event frames (+/- tolerance),
    each true event matched at most once (greedy by distance)."""
    found = sorted(int(f) for f in found)
    truth = sorted(int(t) for t in truth)
    used = set()
    hits = 0
    for f in found:
        cands = [(abs(f - t), i) for i, t in enumerate(truth) if i not in used
                 and abs(f - t) <= tolerance]
        if cands:
            used.add(min(cands)[1])
            hits += 1
    p = hits / len(found) if found else 0.0
    r = hits / len(truth) if truth else 0.0
    f1 = 2 * p * r / (p + r) if p + r else 0.0
    return {"precision": p, "recall": r, "f1": f1, "hits": hits, "found": len(found),
            "truth": len(truth)}
