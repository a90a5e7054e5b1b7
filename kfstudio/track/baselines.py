"""Baselines a user would pick instead of key-frame matching (DESIGN section 6).

- ``lucas_kanade``: pyramidal Lucas-Kanade point tracking of the joints from the first
  frame (cv2.calcOpticalFlowPyrLK), frame to frame, open loop.
- ``anchored_lucas_kanade``: the joints of every key frame tracked forwards and backwards
  with the same LK; each frame blends the tracks of its two neighbouring key frames by
  temporal distance (VATIC's idea in its simplest form).
- ``interpolate_keyframes``: the key frames' joints linearly interpolated (what CVAT does
  between key frames), held before the first and after the last.
- ``keyframe_copy``: the chosen key frame's joints pasted into the frame's region of
  interest, without any transfer by correspondences (exemplar lookup).

The open-loop transfer from the previous frame is in ``openloop.py``.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable

import cv2
import numpy as np

from ..model import Library
from .keyframes import half_joints

LK_WINDOW = 21  # px, OpenCV's default window
LK_LEVELS = 3


def _grey(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def lucas_kanade(frames: Iterable[np.ndarray], start: np.ndarray, *,
                 window: int = LK_WINDOW, levels: int = LK_LEVELS) -> np.ndarray:
    """Joints (N, J, 4) tracked from ``start`` (J, >=2) at frame 0 by pyramidal LK.

    A point whose flow OpenCV marks as lost (status 0) or that leaves the image keeps its
    last position and gets confidence 0; the visibility column is copied from ``start``
    (point tracking cannot tell occlusion).
    """
    start = np.asarray(start, dtype=np.float64)
    if start.ndim != 2 or start.shape[1] < 2:
        raise ValueError(f"start joints must have shape (J, >=2), got {start.shape}")
    visible = start[:, 2] > 0 if start.shape[1] > 2 else np.ones(len(start), bool)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    points = start[:, :2].astype(np.float32).reshape(-1, 1, 2)
    conf = np.ones(len(start))
    out, previous = [], None
    for image in frames:
        grey = _grey(image)
        if previous is not None:
            moved, status, _ = cv2.calcOpticalFlowPyrLK(
                previous, grey, points, None, winSize=(window, window), maxLevel=levels,
                criteria=criteria)
            h, w = grey.shape
            ok = status[:, 0].astype(bool) & np.all(np.isfinite(moved[:, 0]), axis=1)
            ok &= (moved[:, 0, 0] >= 0) & (moved[:, 0, 0] < w) & (moved[:, 0, 1] >= 0)
            ok &= moved[:, 0, 1] < h
            points = np.where(ok[:, None, None], moved, points)
            conf = np.where(ok, conf, 0.0)
        out.append(np.column_stack([points[:, 0].astype(np.float64), visible, conf]))
        previous = grey
    if not out:
        raise ValueError("lucas_kanade needs at least one frame")
    return np.stack(out)


def keyframe_copy(chosen: np.ndarray, halves: tuple[str, ...], library: Library,
                  boxes: np.ndarray) -> np.ndarray:
    """Joints (N, J, 4): per frame and body half, the chosen key frame's joints mapped from
    the key frame's region of interest to the frame's (centre to centre, scaled by the
    boxes' heights); no correspondences are used.

    ``chosen`` (N, H) key-frame index per frame and half (-1: none, joints left at 0);
    ``boxes`` (N, 4) the frames' regions of interest.
    """
    chosen = np.asarray(chosen)
    boxes = np.asarray(boxes, dtype=np.float64)
    n, n_j = len(chosen), len(library.skeleton.joints)
    out = np.zeros((n, n_j, 4))
    for h, half in enumerate(halves):
        ids = list(half_joints(library.skeleton, half))
        for t in range(n):
            c = int(chosen[t, h])
            if c < 0:
                continue
            k = library.keyframes[c]
            kb, fb = np.asarray(k.box, dtype=np.float64), boxes[t]
            scale = (fb[3] - fb[1]) / max(kb[3] - kb[1], 1e-9)
            kc, fc = 0.5 * (kb[:2] + kb[2:]), 0.5 * (fb[:2] + fb[2:])
            out[t, ids, :2] = (k.joints[ids, :2] - kc) * scale + fc
            out[t, ids, 2] = k.joints[ids, 2]
            out[t, ids, 3] = 1.0
    return out


def _track_from(frames: list[np.ndarray], start: int, joints: np.ndarray, stop: int,
                window: int, levels: int) -> np.ndarray:
    """LK track (|stop - start| + 1, J, 4) of ``joints`` from frame ``start`` to ``stop``."""
    step = 1 if stop >= start else -1
    order = [frames[t] for t in range(start, stop + step, step)]
    return lucas_kanade(order, joints, window=window, levels=levels)


def anchored_lucas_kanade(frames: Iterable[np.ndarray], anchors: dict[int, np.ndarray], *,
                          window: int = LK_WINDOW, levels: int = LK_LEVELS) -> np.ndarray:
    """Joints (N, J, 4): LK tracks from every anchor frame (frame -> joints (J, >=3)),
    forwards and backwards; between two anchors a and b frame t blends the track from a
    (weight (b - t) / (b - a)) and the one from b; before the first and after the last
    anchor its track alone."""
    greys = [_grey(f) for f in frames]
    n = len(greys)
    keys = sorted(t for t in anchors if 0 <= t < n)
    if not keys:
        raise ValueError("anchored Lucas-Kanade needs at least one anchor frame")
    first = np.asarray(anchors[keys[0]], np.float64)
    out = np.zeros((n, len(first), 4))
    out[: keys[0] + 1] = _track_from(greys, keys[0], first, 0, window, levels)[::-1]
    for a, b in itertools.pairwise(keys):
        fa = _track_from(greys, a, np.asarray(anchors[a], np.float64), b, window, levels)
        fb = _track_from(greys, b, np.asarray(anchors[b], np.float64), a, window, levels)[::-1]
        w = (b - np.arange(a, b + 1)) / (b - a)
        out[a : b + 1] = w[:, None, None] * fa + (1 - w)[:, None, None] * fb
        out[a : b + 1, :, 2] = np.maximum(fa[:, :, 2], fb[:, :, 2])
    last = keys[-1]
    out[last:] = _track_from(greys, last, np.asarray(anchors[last], np.float64), n - 1,
                             window, levels)
    return out


def interpolate_keyframes(n_frames: int, anchors: dict[int, np.ndarray]) -> np.ndarray:
    """Joints (N, J, 4) linearly interpolated between anchor frames (frame -> joints
    (J, >=3)), held constant before the first and after the last."""
    keys = sorted(t for t in anchors if 0 <= t < n_frames)
    if not keys:
        raise ValueError("interpolation needs at least one anchor frame")
    stack = np.stack([np.asarray(anchors[k], np.float64)[:, :3] for k in keys])
    t = np.arange(n_frames)
    out = np.zeros((n_frames, stack.shape[1], 4))
    for j in range(stack.shape[1]):
        for c in range(2):
            out[:, j, c] = np.interp(t, keys, stack[:, j, c])
    idx = np.clip(np.searchsorted(keys, t), 0, len(keys) - 1)
    out[:, :, 2] = stack[idx, :, 2]
    out[:, :, 3] = 1.0
    return out
