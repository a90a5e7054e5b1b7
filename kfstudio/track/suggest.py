"""Which frame to check next: where a correction is expected to change the track most
(in the spirit of Vondrick and Ramanan's active video annotation).

A frame's score is its uncertainty - low joint confidence, and disagreement with its
neighbours (the joints' jump from the mean of the frames either side, x the region
height) - weighted by how far it is from the nearest frame the user already fixed (a key
frame or a corrected frame): a correction there reaches the most frames that nothing else
anchors. Frames within GAP of an anchor are not suggested.
"""

from __future__ import annotations

import numpy as np

GAP = 3          # frames beside a key frame or correction are not suggested
REACH = 25.0     # frames from the nearest anchor at which the distance weight saturates
JUMP_WEIGHT = 4.0


def frame_uncertainty(joints: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N,) in [0, ~2]: 1 - mean confidence of the located joints, plus JUMP_WEIGHT x the
    median jump of the joints from their neighbours' mean, x the region height (capped 1)."""
    n = len(joints)
    seen = joints[:, :, 2] > 0
    conf = np.where(seen, joints[:, :, 3], np.nan)
    with np.errstate(invalid="ignore"):
        low = 1.0 - np.nan_to_num(np.nanmean(conf, axis=1), nan=0.0)
    jump = np.zeros(n)
    if n >= 3:
        mid = 0.5 * (joints[:-2, :, :2] + joints[2:, :, :2])
        d = np.hypot(*(joints[1:-1, :, :2] - mid).transpose(2, 0, 1))
        h = np.maximum(boxes[1:-1, 3] - boxes[1:-1, 1], 1.0)
        jump[1:-1] = np.minimum(np.median(d, axis=1) / h, 1.0)
    return low + JUMP_WEIGHT * jump


def suggest_frame(joints: np.ndarray, boxes: np.ndarray, anchors) -> int | None:
    """The frame to check next (None when every frame is within GAP of an anchor)."""
    n = len(joints)
    score = frame_uncertainty(joints, boxes)
    anchors = np.array(sorted({int(a) for a in anchors if 0 <= int(a) < n}))
    if len(anchors):
        dist = np.abs(np.arange(n)[:, None] - anchors[None, :]).min(axis=1)
    else:
        dist = np.full(n, int(REACH))
    score = score * np.minimum(dist / REACH, 1.0) + 1e-6 * np.minimum(dist, REACH)
    score[dist <= GAP] = -np.inf
    best = int(np.argmax(score))
    return None if not np.isfinite(score[best]) else best
