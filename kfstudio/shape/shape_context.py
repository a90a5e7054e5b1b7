"""Shape context (Belongie, Malik & Puzicha 2002): the peer matcher users would pick instead."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model import EdgeSet
from .match import NoMatch, begin_match, finish_match, per_keyframe

N_RADIAL, N_ANGULAR = 5, 12
R_INNER, R_OUTER = 0.125, 2.0  # radial bin limits, times the mean pairwise distance


def shape_context_descriptors(points: np.ndarray) -> np.ndarray:
    """Log-polar histograms (n, 5 * 12) of the other points, normalised to sum 1.

    Distances are divided by the mean pairwise distance (scale invariance); angles are
    absolute (no rotation invariance: people are upright, and it keeps left from right).
    """
    n = len(points)
    diff = points[None, :, :] - points[:, None, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    mean = dist[~np.eye(n, dtype=bool)].mean() if n > 1 else 1.0
    r = dist / max(mean, 1e-12)
    edges = np.logspace(np.log10(R_INNER), np.log10(R_OUTER), N_RADIAL + 1)
    r_bin = np.searchsorted(edges, r, side="right") - 1
    theta = np.mod(np.arctan2(diff[..., 1], diff[..., 0]), 2 * np.pi)
    t_bin = np.minimum((theta / (2 * np.pi) * N_ANGULAR).astype(np.int64), N_ANGULAR - 1)
    valid = (r_bin >= 0) & (r_bin < N_RADIAL) & ~np.eye(n, dtype=bool)
    rows = np.repeat(np.arange(n), n).reshape(n, n)[valid]
    cols = (r_bin * N_ANGULAR + t_bin)[valid]
    hist = np.zeros((n, N_RADIAL * N_ANGULAR))
    np.add.at(hist, (rows, cols), 1.0)
    return hist / np.maximum(hist.sum(axis=1, keepdims=True), 1.0)


def chi2_costs_reference(ha: np.ndarray, hb: np.ndarray) -> np.ndarray:
    """Chi-squared cost 0.5 sum (a - b)^2 / (a + b) between all rows, (n_a, n_b) in [0, 1]
    (plain numpy: the reference of ``chi2_costs``)."""
    num = (ha[:, None, :] - hb[None, :, :]) ** 2
    den = ha[:, None, :] + hb[None, :, :]
    return 0.5 * np.sum(np.divide(num, den, out=np.zeros_like(num), where=den > 0), axis=-1)


@njit(cache=True)
def _chi2(ha, hb, out):  # pragma: no cover - compiled
    for i in range(ha.shape[0]):
        for j in range(hb.shape[0]):
            acc = 0.0
            for k in range(ha.shape[1]):
                s = ha[i, k] + hb[j, k]
                if s > 0.0:
                    d = ha[i, k] - hb[j, k]
                    acc += d * d / s
            out[i, j] = 0.5 * acc


def chi2_costs(ha: np.ndarray, hb: np.ndarray) -> np.ndarray:
    """Chi-squared costs (n_a, n_b) as ``chi2_costs_reference``, compiled: the broadcast
    reference allocates n_a x n_b x 60 temporaries, which made shape context cost more per
    frame than order structure for reasons unrelated to the method."""
    ha = np.ascontiguousarray(ha, dtype=np.float64)
    hb = np.ascontiguousarray(hb, dtype=np.float64)
    out = np.empty((len(ha), len(hb)))
    _chi2(ha, hb, out)
    return out


@dataclass(frozen=True)
class PreparedShapeContext:
    edges: EdgeSet
    descriptors: np.ndarray


@dataclass(frozen=True)
class ShapeContextMatcher:
    """Shape context descriptors, chi-squared cost, optimal assignment."""

    assignment: str = "optimal"
    distance: str = "translation"
    name: str = "shape-context"

    def prepare(self, edges: EdgeSet) -> PreparedShapeContext | NoMatch:
        if len(edges) < 4:
            return NoMatch(f"the key frame has {len(edges)} edge points; at least 4 are needed")
        return PreparedShapeContext(edges, shape_context_descriptors(edges.points))

    def match(self, prepared, edges: EdgeSet, allowed=None, frame_descriptors=None):
        prepared, stop = begin_match(self, prepared, edges)
        if stop is not None:
            return stop
        if frame_descriptors is None:
            frame_descriptors = shape_context_descriptors(edges.points)
        cost = chi2_costs(prepared.descriptors, frame_descriptors)
        # scores are positive similarities so that every matcher maximises the same way
        return finish_match(
            prepared.edges, edges, 1.0 - cost + 1e-9, self.assignment, self.distance,
            lambda pairs: float(np.mean(cost[pairs[:, 0], pairs[:, 1]])), allowed=allowed,
        )

    def shared_settings(self, edge_sets: list[EdgeSet], height: float | None = None) -> dict:
        return {}

    def prepare_many(self, edge_sets: list[EdgeSet], shared: dict | None = None) -> list:
        return [self.prepare(e) for e in edge_sets]

    def match_many(self, prepared: list, edges: EdgeSet, allowed=None) -> list:
        """Match one frame against several key frames, computing its descriptors once."""
        masks = per_keyframe(allowed, len(prepared))
        desc = shape_context_descriptors(edges.points) if len(edges) >= 4 else None
        return [self.match(p, edges, m, desc) for p, m in zip(prepared, masks, strict=True)]
