"""Edge points with tangents from images, masks and traced polylines (DESIGN section 1)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..model import EdgeSet

REGIONS = ("whole", "upper", "lower")
TANGENT_SIGMA = 2.0  # px along the chain; raw +/-2 px differences quantise tangents (DESIGN 1)


def region_box(box, region: str = "whole") -> tuple[int, int, int, int]:
    """The (x0, y0, x1, y1) sub-box of ``box`` for "whole", "upper" or "lower" half."""
    if region not in REGIONS:
        raise ValueError(f"unknown region {region!r}; choose from {REGIONS}")
    x0, y0, x1, y1 = (float(v) for v in box)
    if not (x1 >= x0 and y1 >= y0):
        raise ValueError(f"box must be (x0, y0, x1, y1) with x1 >= x0, y1 >= y0, got {box}")
    mid = 0.5 * (y0 + y1)
    if region == "upper":
        y1 = mid
    elif region == "lower":
        y0 = mid
    return round(x0), round(y0), round(x1), round(y1)


def _chain_samples(chain: np.ndarray, step: int, closed: bool):
    """Every step-th point of a pixel chain and its tangent angle from the smoothed chain."""
    chain = chain.astype(np.float64)
    if len(chain) < 2:
        return chain[:0], np.zeros(0)
    mode = "wrap" if closed else "nearest"
    smooth_d = np.stack(
        [gaussian_filter1d(chain[:, c], TANGENT_SIGMA, order=1, mode=mode) for c in (0, 1)],
        axis=1,
    )
    keep = np.arange(0, len(chain), step)
    d = smooth_d[keep]
    return chain[keep], np.mod(np.arctan2(d[:, 1], d[:, 0]), np.pi)


def _split_unvisited(contour: np.ndarray, visited: np.ndarray) -> list[np.ndarray]:
    """Runs of a contour's pixels not yet taken (findContours walks open edges twice)."""
    runs, current = [], []
    for x, y in contour:
        if visited[y, x]:
            if current:
                runs.append(np.array(current))
                current = []
            continue
        visited[y, x] = True
        current.append((x, y))
    if current:
        runs.append(np.array(current))
    return runs


def edges_from_image(
    image: np.ndarray,
    box=None,
    *,
    region: str = "whole",
    step: int = 4,
    low: float = 60,
    high: float = 150,
    min_chain: int = 8,
) -> EdgeSet:
    """Canny edges inside a region of interest, traced into chains, every ``step``-th pixel.

    Args:
        image: (H, W) grey or (H, W, 3) BGR uint8.
        box: (x0, y0, x1, y1) px region of interest, or None for the whole image.
        region: "whole", "upper" or "lower" half of the box.
        step: keep every step-th chain pixel.
        low, high: Canny thresholds (L2 gradient).
        min_chain: chains shorter than this many pixels are dropped (speckle).

    Returns:
        Edge points in full-image coordinates; empty when the region is empty.
    """
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h, w = grey.shape
    x0, y0, x1, y1 = region_box(box if box is not None else (0, 0, w, h), region)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return EdgeSet.empty()
    crop = np.ascontiguousarray(grey[y0:y1, x0:x1])
    edge_map = cv2.Canny(crop, low, high, L2gradient=True)
    contours, _ = cv2.findContours(edge_map, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    visited = np.zeros_like(edge_map, dtype=bool)
    pts, angs = [], []
    for contour in contours:
        for run in _split_unvisited(contour[:, 0, :], visited):
            if len(run) >= min_chain:
                p, a = _chain_samples(run, step, closed=False)
                pts.append(p + (x0, y0))
                angs.append(a)
    if not pts:
        return EdgeSet.empty()
    return EdgeSet(np.concatenate(pts), np.concatenate(angs))


def edges_from_mask(mask: np.ndarray, *, step: int = 4, min_chain: int = 8) -> EdgeSet:
    """Outer and inner (hole) contours of a binary mask, every ``step``-th pixel.

    ``part`` labels each point with its contour's index.
    """
    m = (np.asarray(mask) > 0).astype(np.uint8)
    if m.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {m.shape}")
    contours, _ = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    pts, angs, part = [], [], []
    for c, contour in enumerate(contours):
        if len(contour) >= min_chain:
            p, a = _chain_samples(contour[:, 0, :], step, closed=True)
            pts.append(p)
            angs.append(a)
            part.append(np.full(len(p), c))
    if not pts:
        return EdgeSet.empty()
    return EdgeSet(np.concatenate(pts), np.concatenate(angs), np.concatenate(part))


def edges_from_polyline(vertices, *, closed: bool = True, step: float = 4.0) -> EdgeSet:
    """Points every ``step`` px along a traced polyline, tangent = direction of its segment."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"vertices must have shape (m, 2), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("polyline vertices must be finite")
    if len(v) < 2:
        return EdgeSet.empty()
    if closed:
        v = np.vstack([v, v[:1]])
    seg = np.diff(v, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(length)])
    if cum[-1] == 0:
        return EdgeSet.empty()
    end = cum[-1] - (1e-9 if closed else 0.0)
    s = np.arange(0.0, end + 1e-12, step)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = np.where(length[k] > 0, (s - cum[k]) / np.maximum(length[k], 1e-300), 0.0)
    pts = v[k] + seg[k] * frac[:, None]
    return EdgeSet(pts, np.mod(np.arctan2(seg[k, 1], seg[k, 0]), np.pi))
