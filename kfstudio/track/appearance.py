"""Which key frame a frame looks like, from the shape of the whole region: a HOG descriptor.

The matcher's evidence (agreeing pairs of edge points, ``track.fit``) carries between frames
of one person; across people it is missing (other clothes, build, background: median 0.4-2.9
agreeing pairs on real golf swings of other golfers against 4.6-17.5 with own key frames).
What does carry is the coarse shape of the pose: the region of interest (torso-anchored, one
aspect) scaled to a 64 x 128 window and described by its histograms of oriented gradients
(Dalal & Triggs 2005; OpenCV's HOGDescriptor, 16 px blocks of 8 px cells, 9 orientations),
compared by cosine with the key frames' crops described the same way.

Measured on the three real golf swings (library of 4 phase key frames from one golfer,
upper body; the key-frame skeleton placed on the estimated region, ``transfer.placed``):
choosing the key frame by this distance gave PCK@0.2 0.87 / 0.86 / 0.87 / 0.87 / 0.96 /
0.88 on the six foreign pairs where the matcher's choice gave 0.74 / 0.85 / 0.70 / 0.85 /
0.94 / 0.72, and 0.96 / 0.99 / 0.93 against 0.95 / 0.89 / 0.89 with own key frames
(docs/cross-person.md).
"""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from ..model import Library

WINDOW = (64, 128)  # (w, h) px the region is scaled to
_HOG: list = []


def _hog() -> cv2.HOGDescriptor:
    if not _HOG:
        _HOG.append(cv2.HOGDescriptor(WINDOW, (16, 16), (8, 8), (8, 8), 9))
    return _HOG[0]


def descriptor(crop: np.ndarray) -> np.ndarray:
    """Unit HOG descriptor (D,) of an image of a region of interest (BGR or grey)."""
    if crop.size == 0 or min(crop.shape[:2]) < 2:
        return np.full(_hog().getDescriptorSize(), np.nan, np.float32)
    grey = crop if crop.ndim == 2 else cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
    d = _hog().compute(cv2.resize(grey, WINDOW, interpolation=cv2.INTER_AREA)).ravel()
    return (d / max(float(np.linalg.norm(d)), 1e-9)).astype(np.float32)


def region_crop(image: np.ndarray, box) -> np.ndarray:
    """The pixels of ``box`` (x0, y0, x1, y1), as a key frame's crop is cut."""
    h, w = image.shape[:2]
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    x0, x1 = min(max(x0, 0), w), min(max(x1, 0), w)
    y0, y1 = min(max(y0, 0), h), min(max(y1, 0), h)
    return image[y0:y1, x0:x1]


def keyframe_descriptors(library: Library) -> np.ndarray:
    """(K, D) descriptors of the key frames' crops (NaN rows for a key frame without one)."""
    size = _hog().getDescriptorSize()
    return np.stack([descriptor(k.crop) if k.crop is not None else np.full(size, np.nan)
                     for k in library.keyframes]).astype(np.float32)


def appearance_distances(frames: Iterable[np.ndarray], boxes: np.ndarray,
                         library: Library) -> np.ndarray:
    """(N, K) 1 - cosine between each frame's region and each key frame (inf: a key frame
    without a crop or an empty region)."""
    keys = keyframe_descriptors(library)
    rows = []
    for image, box in zip(frames, np.asarray(boxes, np.float64), strict=False):
        rows.append(1.0 - keys @ descriptor(region_crop(image, box)))
    if len(rows) != len(boxes):
        raise ValueError(f"the video has {len(rows)} frames for {len(boxes)} regions")
    out = np.array(rows, np.float64).reshape(len(boxes), len(library.keyframes))
    return np.where(np.isfinite(out), out, np.inf)
