"""A video's regions brought to its library's key frames: one scale and shift for the video.

A key frame's region is anchored on its torso (``keyframes.body_box``): 1.3 torso lengths
above the neck, 1.75 below the hips. On a video without its own key frames the region comes
from the person detector instead, converted by ratios measured on the sample's upright
player (``region.WINDOW_TO_REGION``). On other people and poses that conversion is off: on
two of the three real golfers (``benchmarks/cross_person.py``) the detected regions were
0.78 and 0.83 times the height of the torso-anchored region of the reference joints, so
the key frame's skeleton placed on them (``transfer.placed``) was a quarter too small and
sat low on the person.

What carries across people is how the region looks (``track.appearance``). So on a sample
of frames the region is scaled (SCALES) and shifted (SHIFTS_Y, SHIFTS_X, in region heights)
to the box whose HOG descriptor is nearest any key frame's crop, and the video's regions
all take the median of those frames' best scale and shifts: one correction for the video,
since the conversion's error is the person's build and framing, while a per-frame search
follows the look's noise. Where the frames' best scales or shifts disagree (AGREE_SCALE,
AGREE_SHIFT), half of them lie at the search's edge (EDGE_SHARE), or the best scale is 1.0
(a shift alone: SCALE_ONLY_SHIFTS), the regions stay as found. Measured
(``benchmarks/cross_person.py``, docs/cross-person.md), upper-body PCK@0.2 of the six
foreign golf pairs 0.848 / 0.866 / 0.794 / 0.805 / 0.963 / 0.899 -> 0.934 / 0.866 / 0.962 /
0.945 / 0.960 / 0.918 (with shifts alone applied, 0.824 and 0.721 on the two pairs they
moved); Pose2Sim's other cameras 0.777 / 0.279 / 0.003 -> 0.776 / 0.230 / 0.000 (without
the agreement check camera 2 fell to 0.501).

It applies only where nothing anchors the regions (no key frame of this video, no box or
region from the user): anchored regions are in the key frames' convention already.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from ..model import Library
from .appearance import descriptor, keyframe_descriptors

SCALES = tuple(float(1.1 ** k) for k in range(-3, 6))  # x the region's size: 0.75-1.61
SHIFTS_Y = (-0.15, -0.075, 0.0, 0.075, 0.15)  # x the region's height
SHIFTS_X = (-0.075, 0.0, 0.075)
SAMPLES = 60  # frames searched (evenly spread over the video)
# the frames' best scales must agree: their upper quartile at most this times the lower
# (one search step either way), or the video keeps its regions
AGREE_SCALE = 1.1 ** 2 + 1e-6
IDENTITY = (1.0, 0.0, 0.0)
# SCALE_ONLY_SHIFTS: a correction that keeps the region's size is not applied. The
# conversion's known error is its scale (0.78 and 0.83 of the reference's height on two of
# the golfers); a shift alone has no such cause, and is where the look aligns the
# library's own framing instead of the person: on the two golf pairs whose median scale
# was 1.0 (golfer 1's library on golfer 3, golfer 3's on golfer 1) the shift lowered the
# region's IoU with the reference box (0.650 -> 0.650, 0.757 -> 0.714) and upper-body
# PCK@0.2 (0.866 -> 0.824, 0.963 -> 0.721), while the four pairs it scaled gained IoU
# (0.527 -> 0.704, 0.757 -> 0.799, 0.650 -> 0.852, 0.527 -> 0.609). Set on those six pairs:
# thin evidence, written down as such.
# EDGE_SHARE: where this share of the frames or more find their best look at the largest
# (or the smallest) scale searched, the look's optimum was not found inside the search (it
# may lie beyond it, or nowhere): the regions stay as found. On Pose2Sim's camera 3 with
# camera 1's library (the subject seen from the other side) half the frames' best scale
# was the largest, x1.61, and the median correction x1.54 made the regions 1.3-1.8 times the
# reference's height (IoU 0.81 -> 0.36-0.53): upper-body PCK@0.2 0.279 -> 0.230. Every
# correction of the golf pairs was inside the search (x1.1, x1.21).
EDGE_SHARE = 0.5
# AGREE_SHIFT: the frames must agree on each shift as on the scale: its quartiles at most one
# search step apart (x the region's height). On the rendered Penn player 2120 (held out) the
# frames' best sideways shifts were the left edge on half of them and the right edge on a
# third, the vertical -0.15 on half: the median correction (x1.1, up 0.11, left 0.04) took
# that player's upper-body PCK@0.2 from 0.759 to 0.491. On the six foreign golf pairs every
# shift's quartiles are within one step (docs/cross-person.md).
AGREE_SHIFT = float(max(np.diff(SHIFTS_Y).max(), np.diff(SHIFTS_X).max())) + 1e-6  # a step
# what a cached correction was found with (a cache key: another rule finds it again)
RULE = repr((SCALES, SHIFTS_Y, SHIFTS_X, SAMPLES, AGREE_SCALE, "no shift alone",
             EDGE_SHARE, AGREE_SHIFT))


def padded_crop(image: np.ndarray, box) -> np.ndarray:
    """The pixels of ``box`` (x0, y0, x1, y1) with black beyond the image, so that a box
    reaching past the border keeps its shape (``appearance.region_crop`` clips instead)."""
    h, w = image.shape[:2]
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    pad = max(0, -x0, -y0, x1 - w, y1 - h)
    if pad:
        image = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)
        x0, y0, x1, y1 = x0 + pad, y0 + pad, x1 + pad, y1 + pad
    return image[y0:y1, x0:x1]


def adjusted(boxes, correction) -> np.ndarray:
    """Boxes (N, 4) scaled about their centres by ``correction`` (scale, dy, dx) and shifted
    by dy, dx x their heights."""
    s, dy, dx = correction
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    h, w = b[:, 3] - b[:, 1], b[:, 2] - b[:, 0]
    cx, cy = (b[:, 0] + b[:, 2]) / 2 + dx * h, (b[:, 1] + b[:, 3]) / 2 + dy * h
    return np.column_stack([cx - s * w / 2, cy - s * h / 2, cx + s * w / 2, cy + s * h / 2])


def best_correction(image: np.ndarray, box, keys: np.ndarray) -> tuple[float, float, float]:
    """(scale, dy, dx) of the searched box nearest (by appearance) any row of ``keys``
    (K, D) unit descriptors; ties go to the first in search order (scale, dy, dx)."""
    best, arg = np.inf, IDENTITY
    for s in SCALES:
        for dy in SHIFTS_Y:
            for dx in SHIFTS_X:
                box_ = adjusted(box, (s, dy, dx))[0]
                d = descriptor(padded_crop(image, box_))
                if not np.isfinite(d).all():
                    continue
                dist = float(np.min(1.0 - keys @ d))
                if dist < best:
                    best, arg = dist, (s, dy, dx)
    return arg


def fit_correction(frame: Callable[[int], np.ndarray], boxes: np.ndarray,
                   library: Library, samples: int = SAMPLES,
                   progress: Callable[[int, int], None] | None = None
                   ) -> tuple[float, float, float]:
    """The video's correction (scale, dy, dx): the median over ``samples`` evenly spread
    frames (``frame(t)`` reads one) of each one's ``best_correction``. IDENTITY where the
    library has no crops, where the frames' best scales or shifts disagree (AGREE_SCALE,
    AGREE_SHIFT), where half of them are at the search's edge (EDGE_SHARE) and where the
    correction is a shift alone."""
    keys = keyframe_descriptors(library)
    keys = keys[np.isfinite(keys).all(axis=1)]
    n = len(boxes)
    if not len(keys) or n == 0:
        return IDENTITY
    frames = np.unique(np.linspace(0, n - 1, min(samples, n)).round().astype(int))
    found = []
    for i, t in enumerate(frames):
        found.append(best_correction(frame(int(t)), boxes[t], keys))
        if progress:
            progress(i + 1, len(frames))
    found = np.array(found)
    for edge in (SCALES[0], SCALES[-1]):  # the optimum beyond the search (EDGE_SHARE)
        if np.mean(np.isclose(found[:, 0], edge)) >= EDGE_SHARE:
            return IDENTITY
    lo, hi = np.percentile(found[:, 0], [25, 75])
    if hi / lo > AGREE_SCALE:  # the frames disagree on the scale: the look does not say
        return IDENTITY
    lo, hi = np.percentile(found[:, 1:], [25, 75], axis=0)
    if np.any(hi - lo > AGREE_SHIFT):  # ... or on a shift (AGREE_SHIFT)
        return IDENTITY
    s, dy, dx = np.median(found, axis=0)
    if abs(s - 1.0) < 1e-6:  # a shift alone is not trusted (SCALE_ONLY_SHIFTS)
        return IDENTITY
    return float(s), float(dy), float(dx)
