"""Joints fused over time: each frame's estimate (matched to the fixed key frames) combined
with the frame-to-frame motion of the joint and the points around it.

Per joint, a Kalman/RTS smoother (``fusion``) whose motion between frames is measured by
pyramidal Lucas-Kanade at the joint and four points around it, tracked forwards and back
(points whose round trip misses by more than ``fb_max`` px are dropped; if none hold, the
step is "lost" and barely constrains), and whose observations are the matched estimates
(spread ``obs_sd`` x box height, wider at low confidence, Student-t so that one misplaced
estimate is pulled back by its neighbours), the key frames' and the user's joints
(anchors), the joints carried from those anchors by the same flow for up to
``track_frames`` frames (``track.anchored``: anchored Lucas-Kanade among the inputs) and
the straight line between two anchors at most as far apart (interpolation, the other
baseline), each observation reweighted on its own. The motion is measured at the current
estimate, then again at the smoothed one.
The loop stays closed: every frame is still matched to the key frames, the flow only ties
neighbouring frames together, so nothing drifts. Each joint's confidence comes from its
smoothed variance: exp(-sd / (``confident_sd`` x box height)).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..model import PROVENANCE
from .anchored import anchored_tracks, interpolated, interpolation_spread, track_spread, true_runs
from .flow import WORK_SIDE, held_median, round_trip, scaled_grey
from .fusion import robust_smooth_many

TRACK_COEFFICIENTS = (-11.95, 3.39, 0.2)  # benchmarks/fusion_fit.py
MATCHED_COEFFICIENTS = (-2.926, -0.266, -0.788, 1.428, 0.368)  # ditto; not the default
INTERP_COEFFICIENTS = (-13.248, 1.461, 3.072, 4.345)  # ditto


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
        motion_grid: ... the later measurements at the smoothed joints rounded to this
            (px; 0: not rounded).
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
    # at most 1/16 px off in x and y (LK's window is 21 px), so that a later measurement is
    # found again (``MotionMemo``) after an edit elsewhere in the video, which moves the
    # smoothed joints far from it by a small fraction of a pixel
    motion_grid: float = 0.125
    confident_sd: float = 0.03
    # the anchored motion tracks observed beside the matched joints (track.anchored), their
    # spread fitted by benchmarks/fusion_fit.py on the tuning clips (the sample, golf swing
    # 1, Pose2Sim cam01 panned; None: no tracks), each for at most ``track_frames`` frames
    # from its anchor (longer ones drifted on the sample: upper PCK@0.2 0.966 -> 0.919
    # uncapped); and the matched joints' spread from the matcher's evidence (track.spread;
    # None: obs_sd / sqrt(confidence)), fitted too but not the default: it lost on the
    # sample and golf swing 2 (docs/accuracy.md, "The fusion's spreads")
    track_coefficients: tuple[float, float, float] | None = TRACK_COEFFICIENTS
    track_frames: int = 30
    matched_coefficients: tuple[float, ...] | None = None
    # the straight line between two anchors of a joint at most ``track_frames`` apart
    # (track.anchored.interpolated), its spread fitted by benchmarks/fusion_fit.py on the
    # tuning clips' reference joints; None: not observed
    interp_coefficients: tuple[float, ...] | None = INTERP_COEFFICIENTS


class MotionMemo(Protocol):
    """Motions measured before (``fuse_joints``' ``motions``): ``get`` the step from frame t
    to t + 1 measured at ``points`` (J, 2) in a region of ``height``, or None; ``put`` one.
    A step is the same only where its frame, points and height are exactly as they were."""

    def get(self, t: int, points: np.ndarray, height: float) -> tuple | None: ...

    def put(self, t: int, points: np.ndarray, height: float, u: np.ndarray,
            q: np.ndarray) -> None: ...


def joint_motions(frames: Iterable[np.ndarray], points: np.ndarray, heights: np.ndarray,
                  config: FusionConfig, memo: MotionMemo | None = None,
                  frame_range: Callable[[int, int], Iterable[np.ndarray]] | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Measured motion (N-1, J, 2) of ``points`` (N, J, 2) from each frame to the next and
    its variance (N-1, J) (px^2), from forward-backward LK of each point and its ring.

    One pass over ``frames``, all joints of a step at once (``joint_motions_reference`` does
    it joint by joint). Splitting the pass into runs of frames in threads was measured
    no faster on 2 cores: OpenCV's LK and the decoder already use both
    [benchmarks/default_speed.py]. ``memo``: steps measured before are taken from it, the
    others are measured and put in it; with ``frame_range`` (frame_range(start, stop)
    iterates those frames) only the frames of the steps measured are read."""
    return _motions(frames, points, heights, config, _step, memo, frame_range)


def joint_motions_reference(frames: Iterable[np.ndarray], points: np.ndarray,
                            heights: np.ndarray, config: FusionConfig
                            ) -> tuple[np.ndarray, np.ndarray]:
    """``joint_motions`` joint by joint (its check)."""
    return _motions(frames, points, heights, config, _step_reference)


def _motions(frames, points, heights, config, step, memo=None, frame_range=None
             ) -> tuple[np.ndarray, np.ndarray]:
    """One pass over the frames (downscaled to WORK_SIDE), ``step`` on each pair of
    neighbours that ``memo`` does not hold (with ``frame_range``: over the runs of frames
    those steps need)."""
    n, n_j = points.shape[:2]
    u = np.zeros((n - 1, n_j, 2))
    q = np.zeros((n - 1, n_j))
    held = np.zeros(max(n - 1, 0), bool)
    if memo is not None:
        for t in range(n - 1):
            hit = memo.get(t, points[t], float(heights[t]))
            if hit is not None:
                u[t], q[t], held[t] = hit[0], hit[1], True
    # a frame is made grey only for a step measured here (as its first or second frame)
    wanted = np.zeros(n, bool)
    wanted[:-1] |= ~held
    wanted[1:] |= ~held
    if frame_range is not None:  # a run's first step is held: no frame before it is needed
        frames = ((t, image) for a, b in true_runs(wanted)
                  for t, image in zip(range(a, b), frame_range(a, b), strict=False))
    else:
        frames = enumerate(frames)
    prev, scale = None, None
    for t, image in frames:
        if scale is None:  # every frame has the first one's size
            scale = min(1.0, WORK_SIDE / max(image.shape[:2]))
        grey = scaled_grey(image, scale) if wanted[t] else None
        if t > 0 and not held[t - 1]:
            u[t - 1], q[t - 1] = step(prev, grey, points[t - 1], heights[t - 1], scale, config)
            if memo is not None:
                memo.put(t - 1, points[t - 1], float(heights[t - 1]), u[t - 1], q[t - 1])
        prev = grey
        if t == n - 1:
            break
    return u, q


def _step(prev: np.ndarray, grey: np.ndarray, points: np.ndarray, height: float,
          scale: float, config: FusionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Motion (J, 2) and its variance (J,) of ``points`` (J, 2) from ``prev`` to ``grey``:
    the median over the joint and its ring of the points whose round trip holds (at least
    two), else no motion with the "lost" spread."""
    d, fb, ok = round_trip(prev, grey, points, height, scale, config)
    held = ok.sum(axis=1) >= 2
    u = np.zeros((len(points), 2))
    sd = np.full(len(points), config.lost_sd * height)
    if held.any():
        u[held] = held_median(d[held], ok[held])
        sd[held] = (config.flow_sd + held_median(fb[held], ok[held])
                    + config.flow_rel * np.hypot(*u[held].T))
    return u, sd**2


def _step_reference(prev, grey, points, height, scale, config):
    """``_step`` joint by joint."""
    d, fb, ok = round_trip(prev, grey, points, height, scale, config)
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


def confidence_spread(joints: np.ndarray, config: FusionConfig) -> np.ndarray:
    """(N, J) a matched joint's spread x the region's height from its confidence alone:
    ``obs_sd`` / sqrt(confidence), the confidence clipped to [0.1, 1]."""
    return config.obs_sd / np.sqrt(np.clip(np.asarray(joints)[:, :, 3], 0.1, 1.0))


def fuse_joints(frames: Callable[[], Iterable[np.ndarray]], joints: np.ndarray,
                provenance: np.ndarray, boxes: np.ndarray,
                config: FusionConfig | None = None, *, spread: np.ndarray | None = None,
                frame_range: Callable[[int, int], Iterable[np.ndarray]] | None = None,
                held: np.ndarray | None = None,
                motions: MotionMemo | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Joints (N, J, 4) fused over time, and their smoothed sd (N, J) in px.

    frames: returns a fresh iterator over the video's frames (read ``iterations`` times).
    joints: (N, J, 4) x, y, visible, confidence per frame (matched, key frame or user).
    provenance: (N, J) index into PROVENANCE; key-frame and user joints are anchors and are
        returned as they are.
    boxes: (N, 4) the frames' regions of interest (their heights scale the spreads).
    spread: (N, J) each matched joint's spread x the region's height (``track.spread``);
        None: ``obs_sd`` / sqrt(confidence).
    frame_range: frame_range(start, stop) iterates frames start..stop-1 (the anchored
        tracks' backward pass reads blocks); None: taken from ``frames`` (decodes from the
        start for each block).
    held: (N, J) joints held where they are, like anchors but starting no motion track
        (the edges of a stretch fused again: ``track.corrections``); None: none.
    With ``config.track_coefficients`` every matched joint is also observed by the motion
    tracks from its anchors (``track.anchored``), forwards and backwards, and with
    ``config.interp_coefficients`` by the line between its two nearest anchors, each
    reweighted on its own: where the matcher and the others disagree, the one the
    neighbouring frames do not support loses.
    motions: steps measured before, and kept for the next call (``MotionMemo``; the
    cache's, so that an edit that changed a few frames' joints tracks only those again):
    the first measurement's, at the joints as given, and the later ones', at the smoothed
    joints on a grid of ``config.motion_grid`` px (an edit moves them far from itself by
    much less).
    """
    config = config or FusionConfig()
    joints = np.asarray(joints, np.float64)
    n, n_j = joints.shape[:2]
    if joints.shape != (n, n_j, 4) or provenance.shape != (n, n_j) or len(boxes) != n:
        raise ValueError(f"joints (N, J, 4), provenance (N, J) and boxes (N, 4) must agree, "
                         f"got {joints.shape}, {provenance.shape}, {np.shape(boxes)}")
    if spread is not None and np.shape(spread) != (n, n_j):
        raise ValueError(f"spread must be (N, J) = {(n, n_j)}, got {np.shape(spread)}")
    if n < 2:
        return joints.copy(), np.zeros((n, n_j))
    heights = np.maximum(np.asarray(boxes, np.float64)[:, 3] - boxes[:, 1], 1.0)
    anchor = np.isin(provenance, [PROVENANCE.index("keyframe"), PROVENANCE.index("user")])
    held = np.zeros((n, n_j), bool) if held is None else np.asarray(held, bool)
    if held.shape != (n, n_j):
        raise ValueError(f"held must be (N, J) = {(n, n_j)}, got {held.shape}")
    fixed_at = anchor | held
    matched = (provenance == PROVENANCE.index("matched")) & ~held
    if spread is None:
        spread = confidence_spread(joints, config)
    sd = np.where(fixed_at, config.anchor_sd, spread * heights[:, None])
    r = np.where(fixed_at | matched, sd**2, np.inf)
    if not np.isfinite(r).any():
        return joints.copy(), np.full((n, n_j), np.inf)
    ys, rs = [joints[:, :, :2]], [r]
    if config.track_coefficients is not None and anchor.any() and matched.any():
        ranged = frame_range or (lambda a, b: itertools.islice(frames(), a, b))
        for track in anchored_tracks(ranged, anchor, joints[:, :, :2], heights, config,
                                     reach=config.track_frames):
            s = track_spread(track, config.track_coefficients) * heights[:, None]
            ys.append(np.nan_to_num(track.points))
            rs.append(np.where(matched & np.isfinite(s), s**2, np.inf))
    if config.interp_coefficients is not None and anchor.any() and matched.any():
        line = interpolated(anchor, joints[:, :, :2], heights, config.track_frames)
        s = interpolation_spread(line, config.interp_coefficients) * heights[:, None]
        ys.append(np.nan_to_num(line.points))
        rs.append(np.where(matched & np.isfinite(s), s**2, np.inf))
    ys = [y.reshape(n, 2 * n_j) for y in ys]
    rs = [np.repeat(r, 2, axis=1) for r in rs]
    fixed = [np.repeat(fixed_at, 2, axis=1)] + [None] * (len(ys) - 1)
    estimate = _filled(joints[:, :, :2], np.isfinite(r))
    for it in range(max(config.iterations, 1)):
        # the later measurements at the smoothed joints on a grid (``motion_grid``): an edit
        # moves the smoothed joints far from it by a small fraction of a pixel, which then
        # measures nothing again (a step is the same only where its points are)
        at = estimate if it == 0 else on_grid(estimate, fixed_at, config.motion_grid)
        u, q = joint_motions(frames(), at, heights, config, motions, frame_range)
        mean, var, _ = robust_smooth_many(ys, rs, u.reshape(n - 1, 2 * n_j),
                                          np.repeat(q, 2, axis=1), fixed=fixed, groups=2)
        estimate = mean.reshape(n, n_j, 2)
        # the next motion is measured at the anchors themselves, not a fraction of a pixel
        # off (the smoother holds them to anchor_sd): LK's round trip is a threshold, and
        # measured 0.3 px off an anchor it held where at the anchor it was lost
        estimate[fixed_at] = joints[:, :, :2][fixed_at]
    sd_out = np.sqrt(var.reshape(n, n_j, 2).max(axis=2))
    out = joints.copy()
    free = ~fixed_at
    out[:, :, :2] = np.where(free[:, :, None], estimate, joints[:, :, :2])
    out[:, :, 3] = np.where(free, np.exp(-sd_out / (config.confident_sd * heights[:, None])),
                            1.0)
    # a joint nothing ever observed stays as it was (unseen)
    never = ~np.isfinite(r).any(axis=0)
    out[:, never] = joints[:, never]
    return out, np.where(free, sd_out, 0.0)


def on_grid(points: np.ndarray, fixed: np.ndarray, grid: float) -> np.ndarray:
    """Points (N, J, 2) rounded to ``grid`` px (0: as they are), except the ``fixed``
    (N, J) ones (the anchors, measured where they are: see ``fuse_joints``)."""
    if grid <= 0:
        return points
    out = np.round(points / grid) * grid
    out[fixed] = points[fixed]
    return out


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
