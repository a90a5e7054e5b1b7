"""Points tracked between two frames by pyramidal Lucas-Kanade, forwards and back: what the
temporal fusion and the anchored tracks measure motion with."""

from __future__ import annotations

import cv2
import numpy as np

LK = {"winSize": (21, 21), "maxLevel": 3,
      "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
WORK_SIDE = 960  # frames larger than this (longer side, px) are tracked downscaled
RING = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], np.float64)

def scaled_grey(image: np.ndarray, scale: float) -> np.ndarray:
    """A frame (BGR or grey) as grey, downscaled by ``scale`` (< 1) with area averaging."""
    g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) \
        if scale < 1 else g



def round_trip(prev: np.ndarray, grey: np.ndarray, points: np.ndarray, height: float,
               scale: float, config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LK of each joint and its ring forwards and back: displacements (J, R, 2) px, the
    round-trip error (J, R) px and which points held (J, R). ``config`` gives the ring's
    radius (x ``height``) and the largest round-trip error kept (``ring``, ``fb_max``)."""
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
