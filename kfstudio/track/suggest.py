"""Which frame to check next: where a correction is expected to change the track most
(in the spirit of Vondrick and Ramanan's active video annotation).

A frame's score is its uncertainty - low joint confidence, and disagreement with its
neighbours (the joints' jump from the mean of the frames either side, x the region
height) - weighted by how far it is from the nearest frame the user already fixed (a key
frame or a corrected frame): a correction there reaches the most frames that nothing else
anchors. Frames within GAP of an anchor are not suggested (a correction there moved them
already) unless a joint travelled MOTION_GAP or more from the anchor (the fastest joint's
steps along the track, x the region height, summed): in a fast stroke (a golf downswing,
where the wrists move and the legs do not) the frame beside a correction can still be
wrong. Their small distance weight puts them after every frame further away.
"""

from __future__ import annotations

import numpy as np

GAP = 3          # frames beside a key frame or correction are not suggested ...
MOTION_GAP = 0.05  # ... unless a joint travelled this far from it (x the region height)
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


def joint_travel(joints: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N,) the joints' travel along the track up to each frame: the cumulative sum of each
    step's largest displacement of the joints located in both frames, x the region
    height."""
    n = len(joints)
    out = np.zeros(n)
    if n < 2:
        return out
    seen = (joints[:-1, :, 2] > 0) & (joints[1:, :, 2] > 0)
    step = np.hypot(*(joints[1:, :, :2] - joints[:-1, :, :2]).transpose(2, 0, 1))
    h = np.maximum(boxes[:-1, 3] - boxes[:-1, 1], 1.0)
    fastest = np.where(seen, np.nan_to_num(step, nan=0.0), 0.0).max(axis=1)  # 0: none seen
    out[1:] = np.cumsum(fastest / h)
    return out


def anchor_distances(joints: np.ndarray, boxes: np.ndarray, anchors) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """(N,) frames and (N,) joint travel (``joint_travel``) from each frame to its nearest
    anchor, each the smaller over the anchors either side (REACH and infinity with no
    anchor)."""
    n = len(joints)
    anchors = np.array(sorted({int(a) for a in anchors if 0 <= int(a) < n}), np.int64)
    if not len(anchors):
        return np.full(n, int(REACH)), np.full(n, np.inf)
    travel = joint_travel(joints, boxes)
    t = np.arange(n)
    right = np.clip(np.searchsorted(anchors, t), 0, len(anchors) - 1)
    left = np.clip(right - 1, 0, len(anchors) - 1)
    frames = np.minimum(np.abs(anchors[left] - t), np.abs(anchors[right] - t))
    moved = np.minimum(np.abs(travel[anchors[left]] - travel),
                       np.abs(travel[anchors[right]] - travel))
    return frames, moved


def suggest_frame(joints: np.ndarray, boxes: np.ndarray, anchors) -> int | None:
    """The frame to check next (None when every frame is an anchor or beside one)."""
    score = frame_uncertainty(joints, boxes)
    dist, moved = anchor_distances(joints, boxes, anchors)
    score = score * np.minimum(dist / REACH, 1.0) + 1e-6 * np.minimum(dist, REACH)
    score[(dist == 0) | ((dist <= GAP) & (moved < MOTION_GAP))] = -np.inf
    best = int(np.argmax(score))
    return None if not np.isfinite(score[best]) else best
