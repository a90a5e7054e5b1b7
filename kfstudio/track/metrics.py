"""Accuracy measures against ground truth."""

from __future__ import annotations

import numpy as np


def box_size(boxes: np.ndarray) -> np.ndarray:
    """max(width, height) of (N, 4) boxes."""
    b = np.asarray(boxes, dtype=np.float64)
    return np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1])


def joint_errors(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Pixel error (N, J) of predicted (N, J, >=2) against true (N, J, 3) joints; NaN where
    the truth has no joint (v = 0)."""
    err = np.hypot(*(np.asarray(pred)[..., :2] - truth[..., :2]).transpose(2, 0, 1))
    return np.where(truth[..., 2] > 0, err, np.nan)


def pck(pred, truth, boxes, alpha: float = 0.2, joints=None) -> float:
    """Share of present joints within alpha x max(box width, height) of the truth."""
    err = joint_errors(pred, truth)
    if joints is not None:
        err = err[:, list(joints)]
    thr = alpha * box_size(boxes)[:, None]
    ok = np.isfinite(err)
    return float(np.mean(err[ok] <= np.broadcast_to(thr, err.shape)[ok])) if ok.any() else 0.0
