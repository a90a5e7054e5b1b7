"""Which key frame a frame looks like: lowest distance, or a Markov chain over key frames."""

from __future__ import annotations

import numpy as np

from .recognise import finite_curve

# Transition costs in units of the typical distance: strokes run through the key frames in
# order, so staying is free, moving on to the next key frame is cheap, anything else dear.
STAY, ADVANCE, JUMP = 0.0, 0.3, 1.5


def choose_lowest(distances: np.ndarray) -> np.ndarray:
    """Per frame the key frame (column) with the lowest distance; -1 where none matched."""
    d = np.asarray(distances, dtype=np.float64)
    out = np.where(np.isfinite(d).any(axis=1), np.argmin(np.where(np.isfinite(d), d, np.inf),
                                                       axis=1), -1)
    return out.astype(np.int64)


def transition_costs(k: int, stay=STAY, advance=ADVANCE, jump=JUMP) -> np.ndarray:
    """(k, k) costs; key frame i -> i + 1 (and the last back to the first) is "advance"."""
    cost = np.full((k, k), jump)
    np.fill_diagonal(cost, stay)
    for i in range(k):
        cost[i, (i + 1) % k] = min(cost[i, (i + 1) % k], advance)
    return cost


def choose_markov(distances: np.ndarray, **costs) -> np.ndarray:
    """Viterbi path over key frames (columns in stroke order) minimising distance + transitions.

    Distances are divided by their median so the transition costs are unitless.
    """
    d = np.column_stack([finite_curve(c) for c in np.asarray(distances, float).T])
    n, k = d.shape
    if n == 0 or k == 0:
        return np.zeros(n, np.int64)
    scale = float(np.median(d)) or 1.0
    emit = d / scale
    trans = transition_costs(k, **costs)
    total = emit[0].copy()
    back = np.zeros((n, k), np.int64)
    for t in range(1, n):
        cand = total[:, None] + trans  # from i (rows) to j (columns)
        back[t] = np.argmin(cand, axis=0)
        total = cand[back[t], np.arange(k)] + emit[t]
    path = np.zeros(n, np.int64)
    path[-1] = int(np.argmin(total))
    for t in range(n - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path
