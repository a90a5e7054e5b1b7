"""Action recognition from distance curves (paper section 3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks, peak_prominences

PROMINENCE = 0.3  # x the curve's spread (90th - 10th percentile)
STROKE_PROMINENCE = 0.6  # ... of a stroke's aligned score (detect_strokes)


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

    At the video's ends only the side inside the video is seen: a minimum near the first or
    last frame must rise on that side alone (the curve is padded with its maximum, as if
    nothing matched outside the video), but the first and last frame themselves are never
    minima (the curve may go on falling outside). Without this a cycle that starts a frame
    or two into the video, or ends it, could not stand out: on the Weizmann jack silhouettes
    9 of 28 cycle starts were lost that way (recall 0.68 -> 0.96; the report's Weizmann
    tables, benchmarks/recognition_rules.py).
    """
    c = finite_curve(curve)
    if len(c) < 3:
        return np.zeros(0, np.int64)
    spread = float(np.percentile(c, 90) - np.percentile(c, 10))
    if spread <= 0:
        return np.zeros(0, np.int64)
    padded = -np.r_[c.max(), c, c.max()]
    # every local minimum (padded indices), never at the first or last frame, nor a flat
    # stretch that reaches either (the curve may go on falling outside the video)
    peaks, flat = find_peaks(padded, plateau_size=1)
    peaks = peaks[(flat["left_edges"] > 1) & (flat["right_edges"] < len(c))]
    # as find_peaks(distance=, prominence=) does it: the deepest of minima closer than
    # min_separation first, then the prominence of those kept
    sep = max(int(min_separation), 1)
    keep = np.zeros(len(peaks), bool)
    blocked = np.zeros(len(padded), bool)  # frames closer than sep to a minimum kept
    for i in np.argsort(-padded[peaks], kind="stable"):
        if not blocked[peaks[i]]:
            keep[i] = True
            blocked[max(peaks[i] - sep + 1, 0):peaks[i] + sep] = True
    peaks = peaks[keep]
    if len(peaks):
        peaks = peaks[peak_prominences(padded, peaks)[0] >= prominence * spread]
    return (peaks - 1).astype(np.int64)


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


SLACK = 0.15  # a key frame may come this much (x its offset) early or late
# time scales searched on request (``speeds``): the stroke's duration over the key frames'
# (slow motion 0.3x -> 3.3), with a smaller slack within each. Not the default: on the
# sample the wide search moved starts off by more than 3 frames and lowered the order
# matcher's F1 from 0.89 to 0.56 (benchmarks: docs/results, the closing notes).
SCALES = tuple(np.geomspace(0.3, 3.3, 25))
SEARCH_SLACK = 0.05
# With ``normalise="z"`` a threshold on the mean robust z means the same on every video, but
# none generalised: -2.5 gave F1 1.00 on the sample and 0.00 on two of three new renders and
# on Weizmann (stop note), so the default keeps the relative prominence rule and no threshold.
Z_MAX_SEARCH = -3.0  # the threshold used with the speed search (a minimum over more chances)
Z_CLIP = 4.0  # one key frame adds at most this to the mean: a lone pose is no stroke
P_MAX = 0.05  # a stroke start must be this unlikely to come from unaligned key frames
PERMUTATIONS = 200  # shuffles of the key frames' curves that calibrate the score per video


def robust_z(curve: np.ndarray) -> np.ndarray:
    """(c - median) / (1.4826 MAD): a score in units of the curve's own spread, so that one
    threshold means the same on every video (non-finite entries as the largest)."""
    c = finite_curve(curve)
    med = float(np.median(c))
    mad = 1.4826 * float(np.median(np.abs(c - med)))
    if mad <= 0:
        mad = float(np.std(c)) or 1.0
    return (c - med) / mad


def aligned_score(curves: np.ndarray, offsets, slack: float = SLACK,
                  scale: float = 1.0, normalise: str = "median") -> np.ndarray:
    """How well a stroke that starts at frame t fits all its key frames, (N,).

    ``curves`` (N, K) are the distance curves of a stroke's key frames in order, ``offsets``
    (K,) their frames relative to the first key frame (from the key frames' source frames).
    Each curve is divided by its median (``normalise="median"``, the default) or put in
    units of its own spread (``"z"``: ``robust_z``, clipped at +/- Z_CLIP), the k-th is read
    at t + scale x offset_k, taking the minimum within +/- slack x scale x offset_k frames,
    and the K values are averaged. Its
    minima are stroke starts: a matched filter over the key-frame sequence, much more
    selective than one key frame's curve (the stroke's first pose is often the player's rest
    pose, seen all the time).
    """
    curves = np.asarray(curves, dtype=np.float64)
    n, k = curves.shape
    total = np.zeros(n)
    for c, off in zip(range(k), offsets, strict=True):
        total += read_at_offset(normalised_curve(curves[:, c], normalise), scale * off, slack)
    return total / max(k, 1)


def normalised_curve(curve: np.ndarray, normalise: str = "median") -> np.ndarray:
    """A distance curve divided by its median ("median") or in robust z clipped at +/- Z_CLIP
    ("z"), non-finite entries as the largest."""
    if normalise == "z":
        return np.clip(robust_z(curve), -Z_CLIP, Z_CLIP)
    if normalise == "median":
        cur = finite_curve(curve)
        med = float(np.median(cur))
        return cur / med if med > 0 else cur
    raise ValueError(f"normalise must be 'median' or 'z', got {normalise!r}")


def read_at_offset(cur: np.ndarray, off: float, slack: float = SLACK) -> np.ndarray:
    """(N,) the curve read at t + off for every t, as its minimum within +/- slack x |off|
    frames (ends held)."""
    from scipy.ndimage import minimum_filter1d

    n, off = len(cur), int(round(off))
    width = int(np.ceil(slack * abs(off)))
    if width:
        cur = minimum_filter1d(cur, 2 * width + 1, mode="nearest")
    shifted = np.full(n, cur[-1] if off >= 0 else cur[0])
    if off >= 0:
        shifted[: n - off] = cur[off:]
    else:
        shifted[-off:] = cur[: n + off]
    return shifted


def stroke_score(curves: np.ndarray, offsets, scales=(1.0,), slack: float = SLACK,
                 normalise: str = "median") -> tuple[np.ndarray, np.ndarray]:
    """The aligned score at the best time scale per frame (N,) and that scale (N,): a stroke
    may run at any speed in ``scales`` (x the key frames' duration)."""
    table = np.stack([aligned_score(curves, offsets, slack, s, normalise) for s in scales])
    best = np.argmin(table, axis=0)
    return table[best, np.arange(table.shape[1])], np.asarray(scales, np.float64)[best]


@dataclass(frozen=True)
class Strokes:
    """Detected stroke starts: frame, aligned score (mean robust z of the key frames at
    their times: lower is a better fit), the stroke's speed relative to the key frames'
    (1 / time scale) and a confidence in [0, 1]: 1 - p, where p is the share of shuffles of
    the key frames' curves (each shifted in time at random, so that they no longer line up)
    whose best score anywhere in the video is as low (None unless asked for: on videos that
    repeat the stroke many times the shuffles line the strokes up with each other, so the
    calibration is far too strict there; the score's fixed threshold is what decides)."""

    frames: np.ndarray
    score: np.ndarray
    speed: np.ndarray
    confidence: np.ndarray | None


def null_minima(curves: np.ndarray, offsets, scales=(1.0,), slack: float = SLACK,
                permutations: int = PERMUTATIONS, seed: int = 0,
                normalise: str = "median") -> np.ndarray:
    """The lowest stroke score of each of ``permutations`` shuffles of the curves (each key
    frame's curve rolled by its own random shift): what unaligned key frames reach."""
    curves = np.asarray(curves, dtype=np.float64)
    n, k = curves.shape
    rng = np.random.default_rng(seed)
    out = np.empty(permutations)
    for i in range(permutations):
        shifts = rng.integers(0, n, k)
        rolled = np.column_stack([np.roll(curves[:, c], shifts[c]) for c in range(k)])
        out[i] = stroke_score(rolled, offsets, scales, slack, normalise)[0].min()
    return out


def detect_strokes(curves: np.ndarray, offsets, *, min_separation: int | None = None,
                   prominence: float = STROKE_PROMINENCE, slack: float = SLACK,
                   scales=(1.0,),
                   normalise: str = "median", z_max: float = np.inf, p_max: float = P_MAX,
                   permutations: int = 0) -> Strokes:
    """Stroke starts (``Strokes``) of a stroke's key-frame curves; see ``aligned_score`` and
    ``stroke_score``.

    A start is a minimum of the best-scale aligned score, at least ``min_separation`` frames
    (default twice the key frames' span, ``stroke_length``) from a deeper one, standing out by
    ``prominence`` x the score's spread, scoring at most ``z_max`` (use with ``normalise``
    "z", where the score is in robust sd units) and, with ``permutations`` shuffles, with
    confidence at least 1 - ``p_max``. The defaults are the rule measured in the report
    (median-normalised curves, the key frames' speed with 15% slack, no absolute threshold).
    """
    score, scale = stroke_score(curves, offsets, scales, slack, normalise)
    if min_separation is None:
        min_separation = stroke_length([0, *list(offsets)])
    frames = find_minima(score, min_separation=min_separation, prominence=prominence)
    frames = frames[score[frames] <= z_max]
    if not permutations:
        return Strokes(frames, score[frames], 1.0 / scale[frames], None)
    null = null_minima(curves, offsets, scales, slack, permutations, normalise=normalise)
    p = np.array([(1 + np.sum(null <= score[f])) / (1 + len(null)) for f in frames])
    keep = p <= p_max
    frames = frames[keep]
    return Strokes(frames, score[frames], 1.0 / scale[frames], 1.0 - p[keep])
