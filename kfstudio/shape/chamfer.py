"""Chamfer matching (exemplar tracking, Toyama & Blake 2001): the cheap peer matcher.

The key frame's edge points are moved by a translation (centroid alignment, then a small
grid search around it) and scored by the mean distance to the nearest frame edge point
(one-directional), or by the mean of that and the frame-to-key-frame distance
(symmetric). Each key frame point's nearest frame point is its correspondence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..model import EdgeSet
from .correspond import matching_distance
from .match import Match, NoMatch, begin_match, per_keyframe, prune

SEARCH = 0.15  # translation search half-width, x the key frame's size
GRID = 9  # search positions per axis (then refined once around the best)
MAX_PAIR = 0.1  # correspondences farther than this x the key frame's size are dropped


@dataclass(frozen=True)
class PreparedChamfer:
    edges: EdgeSet
    tree: cKDTree
    size: float


@dataclass(frozen=True)
class ChamferMatcher:
    """Chamfer distance after the best translation; ``symmetric`` adds frame -> key frame."""

    symmetric: bool = False
    align: str = "search"  # "centroid" or "search"
    distance: str = "translation"
    name: str = "chamfer"

    def prepare(self, edges: EdgeSet):
        if len(edges) < 4:
            return NoMatch(f"the key frame has {len(edges)} edge points; at least 4 are needed")
        size = max(float(np.ptp(edges.points, axis=0).max()), 1.0)
        return PreparedChamfer(edges, cKDTree(edges.points), size)

    def _cost(self, prepared, tree_b, b_points, t):
        d_ab, _ = tree_b.query(prepared.edges.points + t)
        cost = float(np.mean(d_ab))
        if self.symmetric:
            d_ba, _ = prepared.tree.query(b_points - t, distance_upper_bound=prepared.size)
            d_ba = np.minimum(d_ba, prepared.size)  # clutter far away costs a bounded amount
            cost = 0.5 * (cost + float(np.mean(d_ba)))
        return cost

    def best_translation(self, prepared, b: EdgeSet, tree_b) -> tuple[np.ndarray, float]:
        t0 = b.points.mean(axis=0) - prepared.edges.points.mean(axis=0)
        best = (self._cost(prepared, tree_b, b.points, t0), t0)
        if self.align == "centroid":
            return best[1], best[0]
        half = SEARCH * prepared.size
        for width in (half, 2 * half / (GRID - 1)):
            centre = best[1]
            for dx in np.linspace(-width, width, GRID):
                for dy in np.linspace(-width, width, GRID):
                    t = centre + (dx, dy)
                    c = self._cost(prepared, tree_b, b.points, t)
                    if c < best[0]:
                        best = (c, t)
        return best[1], best[0]

    def match(self, prepared, edges: EdgeSet, allowed=None):
        prepared, stop = begin_match(self, prepared, edges)
        if stop is not None:
            return stop
        tree_b = cKDTree(edges.points)
        t, cost = self.best_translation(prepared, edges, tree_b)
        d, nearest = tree_b.query(prepared.edges.points + t)
        keep = d <= MAX_PAIR * prepared.size
        if allowed is not None:
            full = prune(np.ones((len(prepared.edges), len(edges))), allowed)
            keep &= full[np.arange(len(keep)), nearest] > 0
        if not keep.any():
            return NoMatch("no key frame point lies near a frame edge point")
        pairs = np.column_stack([np.flatnonzero(keep), nearest[keep]]).astype(np.int64)
        residual, transform = matching_distance(prepared.edges.points[pairs[:, 0]],
                                                edges.points[pairs[:, 1]], self.distance)
        scores = np.zeros((len(prepared.edges), len(edges)))
        scores[pairs[:, 0], pairs[:, 1]] = 1.0 / (1.0 + d[keep])
        return Match(pairs, residual, scores, transform, cost)

    def shared_settings(self, edge_sets: list[EdgeSet], height: float | None = None) -> dict:
        return {}

    def prepare_many(self, edge_sets: list[EdgeSet], shared: dict | None = None) -> list:
        return [self.prepare(e) for e in edge_sets]

    def match_many(self, prepared: list, edges: EdgeSet, allowed=None) -> list:
        masks = per_keyframe(allowed, len(prepared))
        return [self.match(p, edges, m) for p, m in zip(prepared, masks, strict=True)]
