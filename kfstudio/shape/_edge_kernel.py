"""Numba kernel of the edge tracer (``edges._split_unvisited_reference`` is its check)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def unvisited_runs(pixels, starts, visited):
    """Runs of contour pixels not yet taken, every contour walked in turn.

    ``pixels`` (M, 2) int: the contours' (x, y) pixels one after the other, contour c being
    ``pixels[starts[c]:starts[c + 1]]``; ``visited`` (H, W) bool is marked as pixels are
    taken (findContours walks an open edge twice). Returns the taken pixels (K, 2) in order
    and run offsets (R + 1,): run r is ``out[bounds[r]:bounds[r + 1]]``."""
    out = np.empty((pixels.shape[0], 2), pixels.dtype)
    bounds = np.empty(pixels.shape[0] + 1, np.int64)
    k = 0
    n_runs = 0
    bounds[0] = 0
    for c in range(len(starts) - 1):
        open_run = False
        for i in range(starts[c], starts[c + 1]):
            x, y = pixels[i, 0], pixels[i, 1]
            if visited[y, x]:
                if open_run:
                    n_runs += 1
                    bounds[n_runs] = k
                    open_run = False
                continue
            visited[y, x] = True
            out[k, 0] = x
            out[k, 1] = y
            k += 1
            open_run = True
        if open_run:
            n_runs += 1
            bounds[n_runs] = k
    return out[:k], bounds[: n_runs + 1]
