"""One call from two shapes to correspondences and a distance, behind a matcher interface."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..model import EdgeSet
from .correspond import assign, matching_distance
from .definition import normalise_parts
from .histogram import TypeHistogram, type_histogram
from .votes import normalise_votes, vote_matrix

MODES = ("exact", "fast")
# Fast mode [see benchmarks/bench_matcher.py]: subsets are kept only when all their points lie
# within FAST_RADIUS_FRACTION x the key frame's height of each other (locality, on both sides,
# so the types stay comparable), and the incoming frame's local subsets are further sampled
# with FAST_RHO (one-sided sampling keeps a true agreement with probability rho, not rho^2).
FAST_RADIUS_FRACTION = 0.2
FAST_RHO = 0.25
# The own cost counts a matched pair only when its displacement agrees with the median
# displacement within this x the key frame's height: the joint transfer's agreement
# tolerance (track.transfer.INLIER), not fitted to any data. Against 1 - mean cosine over
# every pair [benchmarks/recognition_rules.py, the report's Weizmann tables]: Weizmann jack
# cycles across actors F1 0.55 -> 0.81, walking steps 0.94 -> 0.97, real Weizmann frames
# 0.73 -> 1.00; tennis renders unchanged on the held-out ones (mean 0.54 -> 0.54), 0.55 ->
# 0.59 on the tuning ones (figures before minima near a clip's ends counted: jack 0.98 since).
OWN_INLIER = 0.05


@dataclass(frozen=True, eq=False)
class Match:
    """Correspondences between shape A (key frame) and shape B (frame).

    Attributes:
        pairs: (k, 2) int64, indices (point of A, point of B).
        distance: residual after the best transform, px^2 (eq. 2 of the paper).
        scores: (n_a, n_b) float64, the matrix the assignment maximised.
        transform: (2, 3) float64, the best transform mapping A's points onto B's.
        own_cost: the matcher's own cost of the assignment (lower is better).
        votes: (n_a, n_b) raw votes V where the matcher has them, else None.
    """

    pairs: np.ndarray
    distance: float
    scores: np.ndarray
    transform: np.ndarray
    own_cost: float
    votes: np.ndarray | None = field(default=None)

    def __bool__(self) -> bool:
        return True

    def pair_points(self, a: EdgeSet, b: EdgeSet) -> tuple[np.ndarray, np.ndarray]:
        """Matched coordinates (k, 2) in A and in B."""
        return a.points[self.pairs[:, 0]], b.points[self.pairs[:, 1]]


@dataclass(frozen=True)
class NoMatch:
    """The result when two shapes cannot be matched; falsy, with the reason."""

    reason: str
    distance: float = float("inf")
    own_cost: float = float("inf")
    pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))

    def __bool__(self) -> bool:
        return False


@runtime_checkable
class Matcher(Protocol):
    """What a shape matcher offers: prepare key frames once, then match frames to them."""

    name: str

    def prepare(self, edges: EdgeSet) -> Any:
        """Precompute whatever the key frame side needs (done once per key frame)."""

    def match(self, prepared: Any, edges: EdgeSet, allowed=None) -> Match | NoMatch:
        """Match a prepared key frame against a frame's edges; ``allowed`` (n_A, n_B) bool,
        if given, forbids the pairs where it is False (pruning V)."""

    def prepare_many(self, edge_sets: list[EdgeSet], shared: dict | None = None) -> list:
        """Prepare several key frames (they may share settings, e.g. a locality radius;
        ``shared``, from ``shared_settings`` of a larger group, fixes them)."""

    def shared_settings(self, edge_sets: list[EdgeSet], height: float | None = None) -> dict:
        """The settings key frames prepared together share (none unless a matcher says);
        ``height``: their shape height fixed beforehand (``Library.settings``)."""
        return {}

    def match_many(self, prepared: list, edges: EdgeSet, allowed=None) -> list:
        """Match one frame against several prepared key frames (``allowed``: None or one
        mask or None per key frame)."""


def too_small(a: EdgeSet, b: EdgeSet, minimum: int = 4) -> NoMatch | None:
    for name, e in (("key frame", a), ("frame", b)):
        if len(e) < minimum:
            return NoMatch(f"the {name} has {len(e)} edge points; at least {minimum} are needed")
    return None


def begin_match(matcher, prepared, edges: EdgeSet):
    """(prepared key frame, None), or (None, the NoMatch that ends the match early).

    ``prepared`` may be what ``matcher.prepare`` returned, or a raw EdgeSet."""
    if isinstance(prepared, EdgeSet):
        prepared = matcher.prepare(prepared)
    if isinstance(prepared, NoMatch):
        return None, prepared
    return prepared, too_small(prepared.edges, edges)


def prune(scores: np.ndarray, allowed) -> np.ndarray:
    """The score matrix with forbidden pairs set to 0 (no evidence: they never pair)."""
    if allowed is None:
        return scores
    allowed = np.asarray(allowed, dtype=bool)
    if allowed.shape != scores.shape:
        raise ValueError(f"allowed must have shape {scores.shape}, got {allowed.shape}")
    return np.where(allowed, scores, 0.0)


def per_keyframe(allowed, n: int) -> list:
    """``allowed`` of match_many as one entry per key frame."""
    if allowed is None:
        return [None] * n
    if len(allowed) != n:
        raise ValueError(f"allowed needs one entry per key frame ({n}), got {len(allowed)}")
    return list(allowed)


def finish_match(a, b, scores, assignment, distance, own_cost_of, votes=None, allowed=None):
    """Assignment, residual and own cost from a score matrix (shared by all matchers)."""
    scores = prune(scores, allowed)
    pairs = assign(scores, assignment)
    if len(pairs) == 0:
        return NoMatch("no pair of points has any supporting evidence")
    d, transform = matching_distance(a.points[pairs[:, 0]], b.points[pairs[:, 1]], distance)
    return Match(pairs, d, scores, transform, float(own_cost_of(pairs)), votes)


def shape_height(edges: EdgeSet) -> float:
    """Extent of the shape, max(width, height) in px (at least 1)."""
    if len(edges) == 0:
        return 1.0
    return max(float(np.ptp(edges.points, axis=0).max()), 1.0)


@dataclass(frozen=True)
class OrderStructureMatcher:
    """Combinatorial geometric hashing by order-structure types (Sullivan & Carlsson).

    mode "exact" counts every 4-subset; "fast" uses locality on both sides and one-sided
    sampling of the frame (see FAST_RADIUS_FRACTION, FAST_RHO). ``normalise`` is applied to V
    before the assignment: "raw" is the paper's, "cosine" measured best (DESIGN section 7).
    """

    mode: str = "fast"
    assignment: str = "optimal"
    normalise: str = "cosine"
    distance: str = "translation"
    parts: tuple[str, ...] | None = None
    radius: float | None = None  # px; fast mode's default comes from the key frame's height
    rho: float | None = None  # frame-side sampling; fast mode's default FAST_RHO
    radius_fraction: float = FAST_RADIUS_FRACTION  # fast mode's radius x the height
    seed: int = 0
    name: str = "order"
    # own cost counting only the pairs whose displacement lies within ``inlier`` x the key
    # frame's height of their median displacement (None: every pair, 1 - mean cosine)
    inlier: float | None = OWN_INLIER

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}; choose from {MODES}")

    def _radius_for(self, edges: EdgeSet) -> float | None:
        if self.radius is not None:
            return self.radius
        return self.radius_fraction * shape_height(edges) if self.mode == "fast" else None

    def prepare(self, edges: EdgeSet, radius: float | None = None) -> TypeHistogram | NoMatch:
        if len(edges) < 4:
            return NoMatch(f"the key frame has {len(edges)} edge points; at least 4 are needed")
        radius = radius if radius is not None else self._radius_for(edges)
        return type_histogram(edges, radius=radius, parts=self.parts)

    def shared_settings(self, edge_sets: list[EdgeSet], height: float | None = None) -> dict:
        """One common locality radius for key frames matched together (from their median
        size, or the ``height`` fixed for them), so that a frame's histogram is computed once
        for all of them."""
        radius = self.radius
        if radius is None and self.mode == "fast":
            if height is None:
                sizes = [shape_height(e) for e in edge_sets if len(e) >= 4]
                height = float(np.median(sizes)) if sizes else None
            radius = self.radius_fraction * height if height else None
        return {"radius": radius}

    def prepare_many(self, edge_sets: list[EdgeSet], shared: dict | None = None) -> list:
        """Prepare key frames with their common radius (``shared_settings`` of these, or of
        the larger group given as ``shared``: a subset prepared alone matches as it would
        in the whole group)."""
        radius = (shared if shared is not None else self.shared_settings(edge_sets))["radius"]
        return [self.prepare(e, radius) for e in edge_sets]

    def frame_sampling(self, radius: float | None) -> dict:
        """What a frame's histogram is built with besides its edges (``type_histogram``'s
        keywords): the frame-side sampling, the locality radius, the seed and the parts."""
        rho = self.rho if self.rho is not None else (FAST_RHO if self.mode == "fast" else 1.0)
        return {"rho": float(rho), "radius": radius, "seed": int(self.seed),
                "parts": normalise_parts(self.parts)}

    def frame_histogram(self, edges: EdgeSet, radius: float | None) -> TypeHistogram:
        return type_histogram(edges, **self.frame_sampling(radius))

    def match(self, prepared, edges: EdgeSet, allowed=None,
              frame_hist: TypeHistogram | None = None):
        prepared, stop = begin_match(self, prepared, edges)
        if stop is not None:
            return stop
        if frame_hist is None or not frame_hist.same_sampling(prepared):
            frame_hist = self.frame_histogram(edges, prepared.radius)
        dtype = np.float64 if self.mode == "exact" else np.float32
        votes = vote_matrix(prepared, frame_hist, dtype=dtype).astype(np.float64)
        if not votes.any():
            return NoMatch("the two shapes share no topological type")
        cosine = normalise_votes(votes, "cosine", prepared, frame_hist)
        scores = cosine if self.normalise == "cosine" else normalise_votes(votes, self.normalise)
        return finish_match(
            prepared.edges, edges, scores, self.assignment, self.distance,
            lambda pairs: self.own_cost(prepared.edges, edges, cosine, pairs), votes, allowed,
        )

    def own_cost(self, a: EdgeSet, b: EdgeSet, cosine: np.ndarray, pairs: np.ndarray) -> float:
        """1 - mean cosine of the matched pairs' votes, where with ``inlier`` a pair whose
        displacement is not within inlier x the key frame's height of the median counts 0:
        topologically alike, geometrically out of place."""
        cos = cosine[pairs[:, 0], pairs[:, 1]]
        if self.inlier is None:
            return 1.0 - float(np.mean(cos))
        d = b.points[pairs[:, 1]] - a.points[pairs[:, 0]]
        off = np.hypot(*(d - np.median(d, axis=0)).T)
        return 1.0 - float(np.sum(cos[off <= self.inlier * shape_height(a)])) / len(cos)

    def match_many(self, prepared: list, edges: EdgeSet, allowed=None,
                   histograms: dict | None = None) -> list:
        """Match one frame against several prepared key frames, sharing the frame's H.
        ``histograms`` (locality radius -> the frame's histogram), when given, is used and
        filled: a caller can keep the histograms it built, or give back ones it kept."""
        cache: dict = {} if histograms is None else histograms
        out = []
        for p, mask in zip(prepared, per_keyframe(allowed, len(prepared)), strict=True):
            hist = None
            if isinstance(p, TypeHistogram) and len(edges) >= 4:
                key = p.radius
                if key not in cache:
                    cache[key] = self.frame_histogram(edges, p.radius)
                hist = cache[key]
            out.append(self.match(p, edges, mask, hist))
        return out


def match(
    a: EdgeSet | TypeHistogram,
    b: EdgeSet,
    *,
    mode: str = "fast",
    assignment: str = "optimal",
    normalise: str = "cosine",
    distance: str = "translation",
    parts=None,
    radius: float | None = None,
    rho: float | None = None,
    seed: int = 0,
) -> Match | NoMatch:
    """Match shape ``a`` (an EdgeSet or its precomputed histogram) to the edges ``b``."""
    matcher = OrderStructureMatcher(mode=mode, assignment=assignment, normalise=normalise,
                                    distance=distance, parts=parts, radius=radius, rho=rho,
                                    seed=seed)
    return matcher.match(a, b)
