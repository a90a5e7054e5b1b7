"""Edge points with tangents from images, masks and traced polylines (DESIGN section 1)."""

from __future__ import annotations

from itertools import pairwise

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..model import EdgeSet
from ._edge_kernel import unvisited_runs

REGIONS = ("whole", "upper", "lower")
TANGENT_SIGMA = 2.0  # px along the chain; raw +/-2 px differences quantise tangents (DESIGN 1)
TANGENT_RADIUS = int(4 * TANGENT_SIGMA + 0.5)  # the smoothing's reach (scipy's default)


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
        [gaussian_filter1d(chain[:, c], TANGENT_SIGMA, order=1, mode=mode,
                           radius=TANGENT_RADIUS) for c in (0, 1)],
        axis=1,
    )
    keep = np.arange(0, len(chain), step)
    d = smooth_d[keep]
    return chain[keep], np.mod(np.arctan2(d[:, 1], d[:, 0]), np.pi)


def _split_unvisited_reference(contour: np.ndarray, visited: np.ndarray) -> list[np.ndarray]:
    """Runs of a contour's pixels not yet taken (findContours walks open edges twice): the
    slow check of ``_edge_kernel.unvisited_runs``, one contour at a time."""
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


def canny_colour(image: np.ndarray, low: float, high: float) -> np.ndarray:
    """Canny edges of a grey or colour image; for colour, the gradient at each pixel is the
    strongest of the three channels' (skin against a blue court barely differs in grey)."""
    if image.ndim == 2:
        return cv2.Canny(image, low, high, L2gradient=True)
    dx = np.stack([cv2.Sobel(image[:, :, c], cv2.CV_16S, 1, 0) for c in range(3)])
    dy = np.stack([cv2.Sobel(image[:, :, c], cv2.CV_16S, 0, 1) for c in range(3)])
    mag = dx.astype(np.int32) ** 2 + dy.astype(np.int32) ** 2
    best = np.argmax(mag, axis=0)[None]
    gx = np.ascontiguousarray(np.take_along_axis(dx, best, 0)[0])
    gy = np.ascontiguousarray(np.take_along_axis(dy, best, 0)[0])
    return cv2.Canny(gx, gy, low, high, L2gradient=True)


def _region_contours(image, box, region, low, high):
    """Canny edges of the region's crop and their contours (all pixels), with the crop's
    offset; None when the region is too small."""
    h, w = image.shape[:2]
    x0, y0, x1, y1 = region_box(box if box is not None else (0, 0, w, h), region)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return None
    edge_map = canny_colour(np.ascontiguousarray(image[y0:y1, x0:x1]), low, high)
    contours, _ = cv2.findContours(edge_map, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    return contours, edge_map, (x0, y0)


def edge_chains(image: np.ndarray, box=None, *, region: str = "whole", low: float = 60,
                high: float = 150, min_chain: int = 8) -> list[np.ndarray]:
    """Canny edge pixels inside a region of interest, traced into chains (full-image px).

    Each chain is (m, 2) int; every edge pixel belongs to at most one chain.
    """
    found = _region_contours(image, box, region, low, high)
    if found is None or not found[0]:
        return []
    contours, edge_map, offset = found
    pixels = np.concatenate([c[:, 0, :] for c in contours]).astype(np.int64)
    starts = np.cumsum([0] + [len(c) for c in contours])
    taken, bounds = unvisited_runs(pixels, starts, np.zeros_like(edge_map, dtype=bool))
    taken += offset
    return [taken[a:b] for a, b in pairwise(bounds) if b - a >= min_chain]


def edge_chains_reference(image: np.ndarray, box=None, *, region: str = "whole",
                          low: float = 60, high: float = 150,
                          min_chain: int = 8) -> list[np.ndarray]:
    """``edge_chains`` contour by contour in Python (its check)."""
    found = _region_contours(image, box, region, low, high)
    if found is None:
        return []
    contours, edge_map, offset = found
    visited = np.zeros_like(edge_map, dtype=bool)
    chains = []
    for contour in contours:
        for run in _split_unvisited_reference(contour[:, 0, :], visited):
            if len(run) >= min_chain:
                chains.append(run + offset)
    return chains


def step_for(n_pixels: int, target: int) -> int:
    """The sampling step that keeps about ``target`` points of ``n_pixels`` edge pixels."""
    return max(1, int(np.ceil(n_pixels / max(target, 1))))


def edges_from_chains(chains: list[np.ndarray], step: int) -> EdgeSet:
    """Every ``step``-th pixel of each chain with its tangent, all chains smoothed in one
    pass: each is padded with TANGENT_RADIUS copies of its end pixels (what mode "nearest"
    reads beyond a chain), so every kept value is the one chain-by-chain smoothing gives
    (``edges_from_chains_reference``)."""
    chains = [c for c in chains if len(c) >= 2]
    if not chains:
        return EdgeSet.empty()
    r = TANGENT_RADIUS
    lengths = np.array([len(c) for c in chains])
    padded = np.concatenate([np.concatenate([np.repeat(c[:1], r, 0), c,
                                             np.repeat(c[-1:], r, 0)])
                             for c in chains]).astype(np.float64)
    d = np.stack([gaussian_filter1d(padded[:, k], TANGENT_SIGMA, order=1, mode="nearest",
                                    radius=r) for k in (0, 1)], axis=1)
    first = np.cumsum(np.r_[0, lengths[:-1] + 2 * r]) + r  # each chain's first pixel
    keep = np.concatenate([f + np.arange(0, m, step) for f, m in zip(first, lengths,
                                                                     strict=True)])
    return EdgeSet(padded[keep], np.mod(np.arctan2(d[keep, 1], d[keep, 0]), np.pi))


def edges_from_chains_reference(chains: list[np.ndarray], step: int) -> EdgeSet:
    """``edges_from_chains`` chain by chain (its check)."""
    pts, angs = [], []
    for chain in chains:
        p, a = _chain_samples(chain, step, closed=False)
        pts.append(p)
        angs.append(a)
    if not pts:
        return EdgeSet.empty()
    return EdgeSet(np.concatenate(pts), np.concatenate(angs))


def edges_from_image(
    image: np.ndarray,
    box=None,
    *,
    region: str = "whole",
    step: int | str = 4,
    target: int = 150,
    low: float = 60,
    high: float = 150,
    min_chain: int = 8,
) -> EdgeSet:
    """Canny edges inside a region of interest, traced into chains, every ``step``-th pixel.

    Args:
        image: (H, W) grey or (H, W, 3) BGR uint8.
        box: (x0, y0, x1, y1) px region of interest, or None for the whole image.
        region: "whole", "upper" or "lower" half of the box.
        step: keep every step-th chain pixel; "auto" picks the step that keeps about
            ``target`` points (a fixed step gives too few points on small frames and too
            many on large ones).
        low, high: Canny thresholds (L2 gradient).
        min_chain: chains shorter than this many pixels are dropped (speckle).

    Returns:
        Edge points in full-image coordinates; empty when the region is empty.
    """
    if step != "auto" and (not isinstance(step, int | np.integer) or step < 1):
        raise ValueError(f"step must be a positive integer or 'auto', got {step!r}")
    chains = edge_chains(image, box, region=region, low=low, high=high, min_chain=min_chain)
    if step == "auto":
        step = step_for(sum(len(c) for c in chains), target)
    return edges_from_chains(chains, int(step))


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
