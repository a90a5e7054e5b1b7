"""A tracked point stays near its parent and inside the image.

A point whose support is lost (a racket's butt when the racket blurs) can be transferred or
fused far from the body; a user's skeleton says where it may be: no further from its parent
than its key frames ever put it, with a margin. A point beyond LIMB_SLACK x its key frames'
largest distance to its parent is pulled back along the same direction to that distance, a
point outside the image onto its border, and either has its confidence lowered to at most
MOVED_CONFIDENCE, so the studio shows it as doubtful.
"""

from __future__ import annotations

import numpy as np

from ..model import Library

LIMB_SLACK = 1.5
MOVED_CONFIDENCE = 0.1


def parent_reach(library: Library) -> np.ndarray:
    """(J,) the largest distance of each joint to its parent over the library's key frames
    (NaN for a root, or where no key frame shows both)."""
    sk = library.skeleton
    out = np.full(len(sk.joints), np.nan)
    for j, p in enumerate(sk.parents):
        if p < 0:
            continue
        d = [np.hypot(*(k.joints[j, :2] - k.joints[p, :2])) for k in library.keyframes
             if k.joints[j, 2] > 0 and k.joints[p, 2] > 0]
        if d:
            out[j] = max(d)
    return out


def keep_near_parents(joints: np.ndarray, library: Library, size: tuple[int, int],
                      free: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Joints (N, J, 4) with every seen point within LIMB_SLACK x its reach of its parent
    (parents first, so a chain follows) and inside the image (``size`` w, h); and (N, J)
    whether each was moved. Only points where ``free`` (N, J) is true move (a key frame's
    or the user's point is where they put it)."""
    out = np.array(joints, np.float64, copy=True)
    n, n_j = out.shape[:2]
    moved = np.zeros((n, n_j), bool)
    free = np.ones((n, n_j), bool) if free is None else np.asarray(free, bool)
    reach = LIMB_SLACK * parent_reach(library)
    w, h = size
    for j in _parents_first(library.skeleton.parents):
        p = library.skeleton.parents[j]
        if p >= 0 and np.isfinite(reach[j]):
            both = (out[:, j, 2] > 0) & (out[:, p, 2] > 0)
            d = out[:, j, :2] - out[:, p, :2]
            dist = np.hypot(d[:, 0], d[:, 1])
            far = both & (dist > reach[j]) & free[:, j]
            if far.any():
                out[far, j, :2] = out[far, p, :2] + d[far] * (reach[j] / dist[far])[:, None]
                moved[far, j] = True
        seen = out[:, j, 2] > 0
        x, y = out[:, j, 0], out[:, j, 1]
        outside = seen & free[:, j] & ((x < 0) | (x > w - 1) | (y < 0) | (y > h - 1))
        out[outside, j, 0] = np.clip(x[outside], 0, w - 1)
        out[outside, j, 1] = np.clip(y[outside], 0, h - 1)
        moved[outside, j] = True
    out[:, :, 3] = np.where(moved, np.minimum(out[:, :, 3], MOVED_CONFIDENCE), out[:, :, 3])
    return out, moved


def _parents_first(parents) -> list[int]:
    order, done = [], set()
    while len(order) < len(parents):
        for j, p in enumerate(parents):
            if j not in done and (p < 0 or p in done):
                order.append(j)
                done.add(j)
    return order
