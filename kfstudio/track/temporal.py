"""Joints fused over time: each frame's estimate (matched to the fixed key frames) combined
with the frame-to-frame motion of the joint and the points around it.

Per joint, a Kalman/RTS smoother (``fusion``) whose motion between frames is measured by
pyramidal Lucas-Kanade at the joint and four points around it, tracked forwards and back
(points whose round trip misses by more than ``fb_max`` px are dropped; if none hold, the
step is "lost" and barely constrains), and whose observations are the matched estimates
(spread ``obs_sd`` x box height, wider at low confidence, Student-t so that one misplaced
estimate is pulled back by its neighbours) and the key frames' and the user's joints
(anchors). The motion is measured at the current estimate, then again at the smoothed one.
The loop stays closed: every frame is still matched to the key frames, the flow only ties
neighbouring frames together, so nothing drifts. Each joint's confidence comes from its
smoothed variance: exp(-sd / (``confident_sd`` x box height)).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from ..model import PROVENANCE
from .fusion import robust_smooth

LK = {"winSize": (21, 21), "maxLevel": 3,
      "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
WORK_SIDE = 960  # frames larger than this (longer side, px) are tracked downscaled
RING = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], np.float64)


@dataclass(frozen=True)
class FusionConfig:
    """Parameters of the temporal fusion (lengths x the region's height unless said).

    Attributes:
        obs_sd: spread of a matched joint about the truth, at confidence 1.
        anchor_sd: spread of a key frame's or the user's joint (px).
        flow_sd: per-step spread of the measured motion beyond its forward-backward
            error (px).
        flow_rel: ... plus this share of the motion's length.
        lost_sd: per-step spread when the flow does not hold.
        fb_max: forward-backward error (px) beyond which a point is dropped.
        ring: radius of the four points around the joint.
        iterations: motion measured at the estimate, smoothed, measured again ...
        confident_sd: the smoothed sd at which confidence is 1/e.
    """

    # set on the tuned sequences (the sample, Pose2Sim cam01 and its panned version): a
    # looser matched estimate (0.10 against 0.04) cut the panned clip's error 15% and cost
    # the sample 0.3 px
    obs_sd: float = 0.10
    anchor_sd: float = 1.0
    flow_sd: float = 0.5
    flow_rel: float = 0.05
    lost_sd: float = 0.2
    fb_max: float = 2.0
    ring: float = 0.015
    iterations: int = 2
    confident_sd: float = 0.03


def scaled_grey(image: np.ndarray, scale: float) -> np.ndarray:
    """A frame (BGR or grey) as grey, downscaled by ``scale`` (< 1) with area averaging."""
    g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) \
        if scale < 1 else g


def joint_motions(frames: Iterable[np.ndarray], points: np.ndarray, heights: np.ndarray,
                  config: FusionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Measured motion (N-1, J, 2) of ``points`` (N, J, 2) from each frame to the next and
    its variance (N-1, J) (px^2), from forward-backward LK of each point and its ring.

    One pass over ``frames``, all joints of a step at once (``joint_motions_reference`` does
    it joint by joint). Splitting the pass into runs of frames in threads was measured
    no faster on 2 cores: OpenCV's LK and the decoder already use both
    [benchmarks/default_speed.py]."""
    return _motions(frames, points, heights, config, _step)


def joint_motions_reference(frames: Iterable[np.ndarray], points: np.ndarray,
                            heights: np.ndarray, config: FusionConfig
                            ) -> tuple[np.ndarray, np.ndarray]:
    """``joint_motions`` joint by joint (its check)."""
    return _motions(frames, points, heights, config, _step_reference)


def _motions(frames, points, heights, config, step) -> tuple[np.ndarray, np.ndarray]:
    """One pass over the frames (downscaled to WORK_SIDE), ``step`` on each pair of
    neighbours."""
    n, n_j = points.shape[:2]
    u = np.zeros((n - 1, n_j, 2))
    q = np.zeros((n - 1, n_j))
    prev, scale = None, 1.0
    for t, image in enumerate(frames):
        if t == 0:
            scale = min(1.0, WORK_SIDE / max(image.shape[:2]))
        grey = scaled_grey(image, scale)
        if prev is not None:
            u[t - 1], q[t - 1] = step(prev, grey, points[t - 1], heights[t - 1], scale, config)
        prev = grey
        if t == n - 1:
            break
    return u, q


def _round_trip(prev, grey, points, height, scale, config):
    """LK of each joint and its ring forwards and back: displacements (J, R, 2) px, the
    round-trip error (J, R) px and which points held (J, R)."""
    n_j = len(points)
    p0 = (points[:, None, :] + config.ring * height * RING[None]).reshape(-1, 2) * scale
    p0 = p0.astype(np.float32).reshape(-1, 1, 2)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, grey, p0, None, **LK)
    p2, st2, _ = cv2.calcOpticalFlowPyrLK(grey, prev, p1, None, **LK)
    fb = np.hypot(*(p2 - p0).reshape(-1, 2).T) / scale
    d = (p1 - p0).reshape(n_j, len(RING), 2) / scale
    ok = ((st1.ravel() > 0) & (st2.ravel() > 0) & np.isfinite(fb)
          & (fb <= config.fb_max)).reshape(n_j, len(RING))
    return d, fb.reshape(n_j, len(RING)), ok


def _step(prev: np.ndarray, grey: np.ndarray, points: np.ndarray, height: float,
          scale: float, config: FusionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Motion (J, 2) and its variance (J,) of ``points`` (J, 2) from ``prev`` to ``grey``:
    the median over the joint and its ring of the points whose round trip holds (at least
    two), else no motion with the "lost" spread."""
    d, fb, ok = _round_trip(prev, grey, points, height, scale, config)
    held = ok.sum(axis=1) >= 2
    u = np.zeros((len(points), 2))
    sd = np.full(len(points), config.lost_sd * height)
    if held.any():
        u[held] = held_median(d[held], ok[held])
        sd[held] = (config.flow_sd + held_median(fb[held], ok[held])
                    + config.flow_rel * np.hypot(*u[held].T))
    return u, sd**2


def held_median(values: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Median along axis 1 of ``values`` (J, R) or (J, R, 2) over the entries ``held``
    (J, R) marks (at least one per row): np.median's value (the middle one, or the mean of
    the middle two), without the masked arrays np.nanmedian takes for small inputs (which
    were a fifth of the fusion's time)."""
    mask = held if values.ndim == 2 else held[..., None]
    ordered = np.sort(np.where(mask, values, np.nan), axis=1)  # the held ones first
    k = held.sum(axis=1)
    shape = (len(k), 1) + (1,) * (values.ndim - 2)
    low = np.take_along_axis(ordered, ((k - 1) // 2).reshape(shape), axis=1)[:, 0]
    high = np.take_along_axis(ordered, (k // 2).reshape(shape), axis=1)[:, 0]
    return (low + high) / 2


def _step_reference(prev, grey, points, height, scale, config):
    """``_step`` joint by joint."""
    d, fb, ok = _round_trip(prev, grey, points, height, scale, config)
    u = np.zeros((len(points), 2))
    q = np.zeros(len(points))
    for j in range(len(points)):
        if ok[j].sum() >= 2:
            u[j] = np.median(d[j, ok[j]], axis=0)
            sd = config.flow_sd + np.median(fb[j, ok[j]]) + config.flow_rel * np.hypot(*u[j])
        else:
            sd = config.lost_sd * height
        q[j] = sd**2
    return u, q


def fuse_joints(frames: Callable[[], Iterable[np.ndarray]], joints: np.ndarray,
                provenance: np.ndarray, boxes: np.ndarray,
                config: FusionConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Joints (N, J, 4) fused over time, and their smoothed sd (N, J) in px.

    frames: returns a fresh iterator over the video's frames (read ``iterations`` times).
    joints: (N, J, 4) x, y, visible, confidence per frame (matched, key frame or user).
    provenance: (N, J) index into PROVENANCE; key-frame and user joints are anchors and are
        returned as they are.
    boxes: (N, 4) the frames' regions of interest (their heights scale the spreads).
    """
    config = config or FusionConfig()
    joints = np.asarray(joints, np.float64)
    n, n_j = joints.shape[:2]
    if joints.shape != (n, n_j, 4) or provenance.shape != (n, n_j) or len(boxes) != n:
        raise ValueError(f"joints (N, J, 4), provenance (N, J) and boxes (N, 4) must agree, "
                         f"got {joints.shape}, {provenance.shape}, {np.shape(boxes)}")
    if n < 2:
        return joints.copy(), np.zeros((n, n_j))
    heights = np.maximum(np.asarray(boxes, np.float64)[:, 3] - boxes[:, 1], 1.0)
    anchor = np.isin(provenance, [PROVENANCE.index("keyframe"), PROVENANCE.index("user")])
    matched = provenance == PROVENANCE.index("matched")
    y = joints[:, :, :2].reshape(n, 2 * n_j)
    conf = np.clip(joints[:, :, 3], 0.1, 1.0)
    sd = np.where(anchor, config.anchor_sd, config.obs_sd * heights[:, None] / np.sqrt(conf))
    r = np.where(anchor | matched, sd**2, np.inf)
    r = np.repeat(r, 2, axis=1)
    fixed = np.repeat(anchor, 2, axis=1)
    if not np.isfinite(r).any():
        return joints.copy(), np.full((n, n_j), np.inf)
    estimate = _filled(joints[:, :, :2], np.isfinite(r[:, ::2]))
    for _ in range(max(config.iterations, 1)):
        u, q = joint_motions(frames(), estimate, heights, config)
        mean, var, _ = robust_smooth(y, r, u.reshape(n - 1, 2 * n_j),
                                     np.repeat(q, 2, axis=1), fixed=fixed, groups=2)
        estimate = mean.reshape(n, n_j, 2)
    sd_out = np.sqrt(var.reshape(n, n_j, 2).max(axis=2))
    out = joints.copy()
    free = ~anchor
    out[:, :, :2] = np.where(free[:, :, None], estimate, joints[:, :, :2])
    out[:, :, 3] = np.where(free, np.exp(-sd_out / (config.confident_sd * heights[:, None])),
                            1.0)
    # a joint nothing ever observed stays as it was (unseen)
    never = ~np.isfinite(r[:, ::2]).any(axis=0)
    out[:, never] = joints[:, never]
    return out, np.where(free, sd_out, 0.0)


def _filled(points: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Points (N, J, 2) with unobserved frames filled from the nearest observed one."""
    out = points.copy()
    t = np.arange(len(points))
    for j in range(points.shape[1]):
        idx = np.flatnonzero(seen[:, j])
        if len(idx) == 0:
            continue
        near = idx[np.clip(np.searchsorted(idx, t), 0, len(idx) - 1)]
        left = idx[np.clip(np.searchsorted(idx, t) - 1, 0, len(idx) - 1)]
        near = np.where(np.abs(left - t) < np.abs(near - t), left, near)
        out[:, j] = points[near, j]
    return out
