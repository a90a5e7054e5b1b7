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


SLACK = 0.15  # a stroke may run this much faster or slower than the key frames' one


def aligned_score(curves: np.ndarray, offsets, slack: float = SLACK) -> np.ndarray:
    """How well a stroke that starts at frame t fits all its key frames, (N,).

    ``curves`` (N, K) are the distance curves of a stroke's key frames in order, ``offsets``
    (K,) their frames relative to the first key frame (from the key frames' source frames).
    Each curve is divided by its median, the k-th is read at t + offset_k, taking the
    minimum within +/- slack x offset_k frames (strokes vary in speed), and the K values are
    averaged. Its minima are stroke starts: a matched filter over the key-frame sequence,
    much more selective than one key frame's curve (the stroke's first pose is often the
    player's rest pose, seen all the time).
    """
    from scipy.ndimage import minimum_filter1d

    curves = np.asarray(curves, dtype=np.float64)
    n, k = curves.shape
    total = np.zeros(n)
    for c, off in zip(range(k), offsets, strict=True):
        cur = finite_curve(curves[:, c])
        med = float(np.median(cur))
        cur = cur / med if med > 0 else cur
        off = int(off)
        width = int(np.ceil(slack * abs(off)))
        if width:
            cur = minimum_filter1d(cur, 2 * width + 1, mode="nearest")
        shifted = np.full(n, cur[-1] if off >= 0 else cur[0])
        if off >= 0:
            shifted[: n - off] = cur[off:]
        else:
            shifted[-off:] = cur[: n + off]
        total += shifted
    return total / max(k, 1)


def detect_strokes(curves: np.ndarray, offsets, *, min_separation: int | None = None,
                   prominence: float = 0.6, slack: float = SLACK) -> tuple[np.ndarray, np.ndarray]:
    """Stroke starts (frames) and their aligned scores; see ``aligned_score``.

    ``min_separation`` defaults to twice the key frames' span (``stroke_length``).
    """
    score = aligned_score(curves, offsets, slack)
    if min_separation is None:
        min_separation = stroke_length([0, *list(offsets)])
    frames = find_minima(score, min_separation=min_separation, prominence=prominence)
    return frames, score[frames]
