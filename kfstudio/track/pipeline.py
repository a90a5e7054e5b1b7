"""The sequence pipeline: localise, extract edges, match every frame to every key frame,
choose key frames, transfer joints (paper sections 3, 4 and 5.1)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..model import PROVENANCE, EdgeSet, Keyframe, Library, Track
from ..shape import ChamferMatcher, NoMatch, OrderStructureMatcher, ShapeContextMatcher
from ..shape.edges import edges_from_image
from ..shape.histogram import TypeHistogram, pack_histogram, unpack_histogram
from ..shape.match import FAST_RADIUS_FRACTION, FAST_RHO, OWN_INLIER
from .bodytrack import allowed_pairs, prunable_sides, reference_keyframe
from .choose import choose_lowest, choose_markov
from .config import LocaliseConfig
from .fit import FIT_PAIRS, keyframe_pairs, look_fit
from .keyframes import TORSO, half_joints
from .pool import map_chunks
from .transfer import placed, placed_blend_spread, transfer_moves

MATCHERS = ("order", "shape-context", "chamfer")
HALVES = ("upper", "lower", "whole")
SCORES = ("residual", "own", "combined")
# combined = w x residual + (1 - w) x own cost, each divided by its median over the frames;
# w fitted on a rendered training sequence (seed 7, not the sample) by maximising the mean
# Spearman correlation with the true pose distance: w = 0.1 (benchmarks/compare_matchers.py)
COMBINED_WEIGHT = 0.1
TORSO_OFF = 0.15  # x the region's height: a transfer whose torso is off the placed key frame
PLACED_CONFIDENCE = 0.5  # confidence of a key-frame joint placed on the region (no evidence)
# Where the key frame a region looks most like is another video's, the placed skeleton is
# the look-weighted mean of the PLACE_NEAREST key frames of the half it looks most like
# (``transfer.placed_blend``, weights exp(-(d - d_min) / PLACE_TAU)); measured in
# docs/cross-person.md, "Several exemplars placed at once". Where the nearest is one of this
# video's own key frames, it alone: blending took golf swing 2's own follow-through from
# 0.995 to 0.950. How far the exemplars lie from their mean widens the joints' spread in the
# fusion (``Track.placed_spread``; without it a wrong blend looked as sure as a right one,
# and the correction loop from another golfer's library needed up to 4 x the clicks).
PLACE_NEAREST = 8
PLACE_TAU = 0.05
# There the placed skeleton is moved so that its shoulders and hips sit on
# the head/body tracker's body quadrangle (``on_body``), where that was found: the region
# is the person detector's box converted by fixed ratios, and on Pose2Sim's camera 2 with
# camera 1's library it sat 0.04 x its height right of and below the reference's
# torso-anchored box, while the tracked torso, which follows the reference key frame's
# colours, lay on the person (upper-body PCK@0.2 0.828 -> 0.908, docs/cross-person.md).
BODY_CORNERS = ("r_shoulder", "l_shoulder", "l_hip", "r_hip")  # bodytrack.quadrangles' order
# Only where the reference key frame's body quadrangle is at least this wide for its height
# (``body_aspect``): golf seen down the line has a torso 0.06 as wide as tall at address (a
# strip a few pixels wide), and golfer 3's strip fitted the dark trees beside golfers 1 and
# 2 well enough to be "found" there (colour SSD 0.002, the limit 0.01), 0.1-0.25 x the
# region's height off the person: 0.988 -> 0.604 and 0.904 -> 0.231. The references
# measured are 0.06 (the three golfers) or 0.46-0.64 (Pose2Sim, the Penn key player, the
# sample), so the threshold sits in a wide gap, not on a tuned edge.
MIN_BODY_ASPECT = 0.25
HISTOGRAM_FORMAT = "type-histogram-1"  # how kept frame histograms are packed (first in their key)
# how kept frame edges are packed and found, likewise (``_chunk_edges``): they are looked up
# by frame and region, not by what they are, so a change to the edge finder
# (``shape.edges``) must change this too, or a kept entry would stand for the new edges
EDGES_FORMAT = "frame-edges-1"


def score_table(results, score: str, weight: float = COMBINED_WEIGHT) -> np.ndarray:
    """(N, K) per-frame score of every key frame for ``score`` (lower is better)."""
    if score == "residual":
        return results.distances
    if score == "own":
        return results.own_costs
    if score != "combined":
        raise ValueError(f"unknown score {score!r}; choose from {SCORES}")

    def norm(table):
        out = np.array(table, dtype=np.float64)
        for c in range(out.shape[1]):
            ok = np.isfinite(out[:, c])
            med = np.median(out[ok, c]) if ok.any() else 1.0
            out[:, c] /= med if med > 0 else 1.0
        return out

    return weight * norm(results.distances) + (1 - weight) * norm(results.own_costs)


@dataclass(frozen=True)
class PipelineOptions:
    """Everything that decides the result of a run (and so keys its cache)."""

    matcher: str = "order"
    mode: str = "fast"
    score: str = "residual"  # which score chooses key frames: residual, own or combined
    prune: bool = True  # prune V by the head/body quadrangles (paper 5.2)
    prune_tolerance: float = LocaliseConfig().prune_tolerance
    own_inlier: float | None = OWN_INLIER  # OrderStructureMatcher.inlier (None: all pairs)
    # the frame's subset sampling rate and the locality radius (x the key frames' height) of
    # the fast order-structure matcher (OrderStructureMatcher.rho, .radius_fraction)
    rho: float = FAST_RHO
    radius_fraction: float = FAST_RADIUS_FRACTION

    def __post_init__(self) -> None:
        if self.matcher not in MATCHERS:
            raise ValueError(f"unknown matcher {self.matcher!r}; choose from {MATCHERS}")
        if self.score not in SCORES:
            raise ValueError(f"unknown score {self.score!r}; choose from {SCORES}")

    def make_matcher(self):
        if self.matcher == "order":
            return OrderStructureMatcher(mode=self.mode, inlier=self.own_inlier, rho=self.rho,
                                         radius_fraction=self.radius_fraction)
        if self.matcher == "chamfer":
            return ChamferMatcher()
        return ShapeContextMatcher()


@dataclass(frozen=True, eq=False)
class FrameResults:
    """Every frame against every key frame.

    Attributes:
        distances: (N, K) matching distance (inf: no match).
        own_costs: (N, K) the matcher's own cost.
        joints: (N, K, J, 4) joints transferred from each key frame.
        n_edges: (N, 2) edge points of the upper and lower region.
        pairs: per frame, per key frame, the correspondences the joints were transferred
            with as (key-frame point indices (m,) int32, displacements (m, 2) float64), or
            None for no match (``track.transfer.transfer_moves``); None when not kept.
    """

    distances: np.ndarray
    own_costs: np.ndarray
    joints: np.ndarray
    n_edges: np.ndarray
    pairs: list | None = None


def half_settings(keyframes) -> dict[str, dict]:
    """Per body half, what its key frames derive together: the frames' edge sampling step
    (the median of theirs) and the shape height (the median of theirs) that sets the
    matcher's common locality radius."""
    from ..shape.match import shape_height

    out = {}
    for half in HALVES:
        ks = [k for k in keyframes if k.half == half]
        heights = [shape_height(k.edges) for k in ks if len(k.edges) >= 4]
        if ks:
            out[half] = {"step": int(np.median([k.step for k in ks])),
                         "height": float(np.median(heights)) if heights else None}
    return out


def pinned(library: Library) -> Library:
    """The library with its halves' settings fixed (``Library.settings``) where they are
    not yet: from then on adding, removing or editing a key frame changes no other key
    frame's matches (the settings and with them the cache keys stay)."""
    from dataclasses import replace

    derived = half_settings(library.keyframes)
    have = dict(library.settings or {})
    return replace(library, settings={**derived, **{h: v for h, v in have.items()
                                                    if h in derived}})


def group_settings(library: Library, options: PipelineOptions) -> dict[str, tuple]:
    """Per body half, what its key frames share when matched: the frames' edge sampling step
    and the matcher's shared settings (a common radius), from the library's fixed settings
    (``Library.settings``) or, where it has none, derived from the half's key frames. A key
    frame's matches depend on these as much as on itself (they key its cache)."""
    matcher = options.make_matcher()
    fixed = library.settings or {}
    derived = half_settings(library.keyframes)
    out = {}
    for half, d in derived.items():
        ks = [k for k in library.keyframes if k.half == half]
        s = fixed.get(half) or d
        out[half] = (int(s["step"]), matcher.shared_settings([k.edges for k in ks],
                                                             height=s.get("height")))
    return out


class PreparedLibrary:
    """A library with its key frames prepared once for one matcher; with ``only`` just those
    key frames (by index), prepared with the settings of their whole half, so that they
    match exactly as in a run of the whole library."""

    def __init__(self, library: Library, options: PipelineOptions, only=None):
        self.library = library
        self.options = options
        self.matcher = options.make_matcher()
        self.groups: dict[str, list[int]] = {}
        self.prepared: dict[int, object] = {}
        self.steps: dict[str, int] = {}
        wanted = None if only is None else {int(i) for i in only}
        for half, (step, shared) in group_settings(library, options).items():
            idx = [i for i, k in enumerate(library.keyframes) if k.half == half
                   and (wanted is None or i in wanted)]
            if not idx:
                continue
            self.groups[half] = idx
            edges = [library.keyframes[i].edges for i in idx]
            self.prepared.update(zip(idx, self.matcher.prepare_many(edges, shared), strict=True))
            self.steps[half] = step
        # per key frame of the upper body: the quadrangle side of each of its edge points
        self.sides: dict[int, np.ndarray] = {}
        if options.prune:
            for half in ("upper", "whole"):
                for i in self.groups.get(half, ()):
                    self.sides[i] = prunable_sides(library.keyframes[i], library.skeleton,
                                                   options.prune_tolerance)


def frame_edges(image: np.ndarray, box, half: str, step: int) -> EdgeSet:
    region = half if half in ("upper", "lower") else "whole"
    return edges_from_image(image, box, region=region, step=step)


def _allowed(prep: PreparedLibrary, idx, edges: EdgeSet, box, quads):
    if quads is None or not prep.sides:
        return None
    tol = prep.options.prune_tolerance * (box[3] - box[1])
    return [allowed_pairs(prep.sides[i], edges.points, quads, tol) if i in prep.sides else None
            for i in idx]


def process_frame(image: np.ndarray, box, prep: PreparedLibrary, quads=None):
    """(distances (K,), own costs (K,), joints (K, J, 4), edge counts (2,), correspondences
    (K,) as in ``FrameResults.pairs``) for one frame.

    ``quads`` (2, 4, 2): the frame's head and body quadrangles, used to prune V."""
    return match_edges(prep_edges(image, box, prep), box, prep, quads)


def prep_edges(image: np.ndarray, box, prep: PreparedLibrary) -> dict[str, EdgeSet]:
    """The frame's edge points of each half the prepared key frames match."""
    return {half: frame_edges(image, box, half, prep.steps[half]) for half in prep.groups}


def match_edges(edges_by_half: dict[str, EdgeSet], box, prep: PreparedLibrary, quads=None,
                histograms: dict[str, dict] | None = None):
    """``process_frame`` from the frame's edges; ``histograms`` (half -> the matcher's
    histograms of the frame, ``OrderStructureMatcher.match_many``) is used and filled."""
    lib = prep.library
    k_all, n_j = len(lib.keyframes), len(lib.skeleton.joints)
    dist = np.full(k_all, np.inf)
    own = np.full(k_all, np.inf)
    joints = np.zeros((k_all, n_j, 4))
    counts = np.zeros(2, np.int64)
    corr: list = [None] * k_all
    for half, idx in prep.groups.items():
        edges = edges_by_half[half]
        counts[0 if half != "lower" else 1] = len(edges)
        prepared = [prep.prepared[i] for i in idx]
        allowed = _allowed(prep, idx, edges, box, quads)
        if histograms is None:
            results = prep.matcher.match_many(prepared, edges, allowed)
        else:  # an OrderStructureMatcher's (``_run_chunk``)
            results = prep.matcher.match_many(prepared, edges, allowed,
                                              histograms.setdefault(half, {}))
        ids = half_joints(lib.skeleton, half)
        for i, m in zip(idx, results, strict=True):
            if isinstance(m, NoMatch):
                continue
            dist[i], own[i] = m.distance, m.own_cost
            k = lib.keyframes[i]
            disp = edges.points[m.pairs[:, 1]] - k.edges.points[m.pairs[:, 0]]
            corr[i] = (m.pairs[:, 0].astype(np.int32), disp)
            joints[i] = transfer_moves(k, m.pairs[:, 0], disp, ids)
    return dist, own, joints, counts, corr


def _half_radius(prep: PreparedLibrary, half: str) -> float | None:
    """The locality radius the half's key frames share (``shared_settings``; any prepared
    one's: a key frame too small to match has none)."""
    return next((p.radius for i in prep.groups[half]
                 if isinstance(p := prep.prepared[i], TypeHistogram)), None)


def _histogram_signature(prep: PreparedLibrary, edges: list[dict[str, EdgeSet]],
                         half: str) -> list:
    """What one half's histograms of a chunk of frames depend on: each frame's edges and the
    matcher's frame-side settings (the half's locality radius)."""
    radius = _half_radius(prep, half)
    out: list = [HISTOGRAM_FORMAT, half, prep.matcher.frame_sampling(radius)]
    for by_half in edges:
        e = by_half[half]
        out += [e.points, e.angles, e.part if e.part is not None else np.zeros(0)]
    return out


def _kept_histograms(store, prep: PreparedLibrary, edges: list[dict[str, EdgeSet]],
                     half: str) -> list[dict]:
    """Per frame of a chunk, the half's histograms ``store`` kept (radius -> histogram;
    all empty where it kept none or they do not fit the edges)."""
    out: list[dict] = [{} for _ in edges]
    arrays = store.load(_histogram_signature(prep, edges, half))
    if arrays is None:
        return out
    radius = _half_radius(prep, half)
    for j, by_half in enumerate(edges):
        fields = {name.split("_", 1)[1]: a for name, a in arrays.items()
                  if name.startswith(f"{j}_")}
        if not fields:
            continue
        h = unpack_histogram(by_half[half], fields, **prep.matcher.frame_sampling(radius))
        if h is None:
            return [{} for _ in edges]  # a damaged entry: built again, all of it
        out[j] = {radius: h}
    return out


def _keep_histograms(store, prep: PreparedLibrary, edges: list[dict[str, EdgeSet]],
                     half: str, hists: list[dict]) -> None:
    arrays = {}
    for j, by_radius in enumerate(hists):
        for h in by_radius.values():
            packed = pack_histogram(h)
            if packed is not None:
                arrays.update({f"{j}_{k}": a for k, a in packed.items()})
    if arrays:
        store.save(_histogram_signature(prep, edges, half), arrays)


def _edges_signature(frames, boxes, half: str, step: int) -> list:
    """What one half's edges of a chunk of frames depend on besides the video (the store is
    the video's): the frames, their regions and the half's sampling step."""
    return [EDGES_FORMAT, half, int(step), np.asarray(frames, np.int64),
            np.asarray(boxes, np.float64)]


def _pack_edges(edges: list[EdgeSet]) -> dict[str, np.ndarray]:
    """A chunk's edge sets of one half as flat arrays (``_unpack_edges`` gives them back)."""
    part_type = next((e.part.dtype for e in edges if e.part is not None), np.int64)
    return {"edges_counts": np.array([len(e) for e in edges], np.int64),
            "edges_points": np.concatenate([e.points for e in edges]).reshape(-1, 2),
            "edges_angles": np.concatenate([e.angles for e in edges]),
            "edges_has_part": np.array([e.part is not None for e in edges], bool),
            "edges_part": np.concatenate([e.part if e.part is not None
                                          else np.zeros(len(e), part_type) for e in edges]
                                         ).astype(part_type)}


def _unpack_edges(arrays, n: int) -> list[EdgeSet] | None:
    """``_pack_edges``'s arrays as ``n`` edge sets; None where absent or not of that shape."""
    try:
        counts = np.asarray(arrays["edges_counts"], np.int64)
        points, angles = arrays["edges_points"], arrays["edges_angles"]
        has_part, part = np.asarray(arrays["edges_has_part"], bool), arrays["edges_part"]
        total = int(counts.sum()) if len(counts) else 0
        if len(counts) != n or len(has_part) != n or (counts < 0).any() \
                or points.shape != (total, 2) or angles.shape != (total,) \
                or part.shape != (total,):
            return None
        ends = np.cumsum(counts)
        return [EdgeSet(points[a:b], angles[a:b], part[a:b] if has else None)
                for a, b, has in zip(ends - counts, ends, has_part, strict=True)]
    except (KeyError, TypeError, ValueError, IndexError):  # a damaged or foreign entry
        return None


def _chunk_edges(video, prep: PreparedLibrary, frames, boxes, store) -> list[dict[str, EdgeSet]]:
    """``prep_edges`` of each frame of a chunk, each half's taken from ``store`` where it
    kept them: a key frame added later then reads no frame of the video (the edges are what
    the frames give exactly; about 10 KB a frame and half against 0.75 MB of histograms)."""
    if not len(frames):
        return []
    out: list[dict[str, EdgeSet]] = [{} for _ in frames]
    missing = {}  # half -> its entry's signature
    for half in prep.groups:
        sig = _edges_signature(frames, boxes, half, prep.steps[half])
        hit = store.load(sig)
        kept = None if hit is None else _unpack_edges(hit, len(frames))
        if kept is None:
            missing[half] = sig
        else:
            for by_half, e in zip(out, kept, strict=True):
                by_half[half] = e
    if missing:
        for by_half, f, b in zip(out, frames, boxes, strict=True):
            image = video[int(f)]
            for half in missing:
                by_half[half] = frame_edges(image, b, half, prep.steps[half])
        for half, sig in missing.items():
            store.save(sig, _pack_edges([by_half[half] for by_half in out]))
    return [{half: by_half[half] for half in prep.groups} for by_half in out]  # its order


def _match_chunk_kept(video, prep: PreparedLibrary, frames, boxes, quads, store) -> list:
    """``process_frame`` for a chunk of frames with their edges and histograms kept in
    ``store`` (per half: a key frame added later matches its half's without reading a frame
    or building a histogram)."""
    edges = _chunk_edges(video, prep, frames, boxes, store)
    kept = {half: _kept_histograms(store, prep, edges, half) for half in prep.groups}
    had = {half: sum(map(len, h)) for half, h in kept.items()}
    out = [match_edges(e, b, prep, q, {half: kept[half][j] for half in kept})
           for j, (e, b, q) in enumerate(zip(edges, boxes, quads, strict=True))]
    for half, hists in kept.items():
        if sum(map(len, hists)) > had[half]:  # some were built here
            _keep_histograms(store, prep, edges, half, hists)
    return out


# -- process pool ---------------------------------------------------------------------------
def _prepare(worker: dict, library: Library, options: PipelineOptions, only=None) -> None:
    worker["prep"] = PreparedLibrary(library, options, only)


def _run_chunk(worker: dict, frames: Sequence[int], boxes: np.ndarray, quads, only=None,
               store=None):
    video, prep = worker["frames"], worker["prep"]
    quads = [None] * len(frames) if quads is None else quads
    if store is None or not isinstance(prep.matcher, OrderStructureMatcher):
        out = [process_frame(video[int(f)], b, prep, q)
               for f, b, q in zip(frames, boxes, quads, strict=True)]
    else:
        out = _match_chunk_kept(video, prep, frames, boxes, quads, store)
    if only is None:
        return out
    cols = list(only)
    return [(d[cols], o[cols], j[cols], c, [p[i] for i in cols]) for d, o, j, c, p in out]


def match_frames(open_frames: Callable, library: Library, boxes: np.ndarray,
                 options: PipelineOptions, *, frames: Sequence[int] | None = None,
                 workers: int = 1, quads=None, progress: Callable[[int], None] | None = None,
                 partial: Callable[[list, list], None] | None = None,
                 only: Sequence[int] | None = None, keep_pairs: bool = True,
                 histograms=None) -> FrameResults:
    """Match ``frames`` (default: all) of a video to every key frame (or the key frames
    ``only``, whose columns come back in that order), in a process pool.

    ``open_frames()`` returns a random-access reader of the video (picklable: each worker
    opens its own). ``quads`` (N, 2, 4, 2): head/body quadrangles per frame for pruning
    (None: no pruning). ``progress(n)`` is called after each chunk of n frames and
    ``partial(frames, results)`` with its per-frame results; an exception raised by either
    cancels the run (the pool's pending chunks are dropped). Without ``keep_pairs`` the
    correspondences go to ``partial`` only (``FrameResults.pairs`` None), so that a long
    video's are never all in memory. ``histograms``: a store of the frames' type histograms
    (``load(signature)`` -> arrays or None, ``save(signature, arrays)``; picklable, used in
    the workers) that keeps them between runs, so that matching another key frame later
    builds none again; a kept histogram is exactly the one that would be built.
    """
    frames = list(range(len(boxes))) if frames is None else list(frames)
    quads = None if quads is None or not options.prune else np.asarray(quads)
    chunk = 16
    chunks = [frames[s : s + chunk] for s in range(0, len(frames), chunk)]
    only = None if only is None else [int(i) for i in only]
    args = [(c, boxes[c], None if quads is None else quads[c], only, histograms)
            for c in chunks]
    arrays: list[np.ndarray] = []  # the four results, filled chunk by chunk (no lists to stack)
    pairs: list = []

    def done(i: int, res) -> None:
        if not arrays:
            arrays.extend(np.zeros((len(frames), *np.shape(x)), np.asarray(x).dtype)
                          for x in res[0][:4])
        rows = slice(i * chunk, i * chunk + len(res))
        for part, out in enumerate(arrays):
            out[rows] = [r[part] for r in res]
        if keep_pairs:
            pairs.extend(r[4] for r in res)
        if partial:
            partial(chunks[i], res)
        if progress:
            progress(len(chunks[i]))

    map_chunks(open_frames, _run_chunk, args, workers=workers, init=_prepare,
               init_args=(library, options, only), done=done, keep=False)
    if not arrays:
        raise ValueError("no frames to match")
    return FrameResults(*arrays, pairs=pairs if keep_pairs else None)


def default_workers() -> int:
    return max(1, min(4, (os.cpu_count() or 1)))


# -- from frame results to a track ------------------------------------------------------------
def choose_keyframes(results: FrameResults, library: Library, markov: bool,
                     score: str = "residual", appearance: np.ndarray | None = None
                     ) -> dict[str, np.ndarray]:
    """Chosen key frame (library index, -1 none) per frame for every half in the library.

    With ``appearance`` (N, K) (``track.appearance``), a frame where the key frame the score
    chose has fewer than FIT_PAIRS agreeing pairs, and whose region looks like a key frame
    (``fit.look_fit`` >= 0.5), takes the key frame it looks most like instead: without the
    matcher's evidence its score ranks nothing. (Taking the look on
    every frame instead was measured too, on the nine golf pairs of docs/cross-person.md:
    better on golfer 3's own swing, 0.899 -> 0.940, worse on four pairs, by up to 0.05.)"""
    chosen = {}
    table = score_table(results, score)
    for half in HALVES:
        idx = [i for i, k in enumerate(library.keyframes) if k.half == half]
        if not idx:
            continue
        d = table[:, idx]
        local = choose_markov(d) if markov else choose_lowest(d)
        no_match = ~np.isfinite(d).any(axis=1)
        ch = np.where(no_match | (local < 0), -1, np.asarray(idx)[np.maximum(local, 0)])
        if appearance is not None:
            look = np.asarray(appearance, np.float64)[:, idx]
            weak = _chosen_pairs(results, library, ch) < FIT_PAIRS
            weak &= (look_fit(look) >= 0.5) & ~no_match
            ch = np.where(weak, np.asarray(idx)[np.argmin(np.where(np.isfinite(look), look,
                                                                   np.inf), axis=1)], ch)
        chosen[half] = ch
    return chosen


def _chosen_pairs(results: FrameResults, library: Library, chosen: np.ndarray) -> np.ndarray:
    """(N,) agreeing pairs of each frame's chosen key frame (library index; 0 where -1)."""
    out = np.zeros(len(chosen))
    for c in np.unique(chosen[chosen >= 0]):
        at = chosen == c
        out[at] = keyframe_pairs(results.own_costs, results.n_edges, library, int(c))[at]
    return out


def _torso_off(moved: np.ndarray, put: np.ndarray, seen: np.ndarray, torso: np.ndarray,
               height: float) -> bool:
    """Whether transferred joints' torso lies farther than TORSO_OFF x the region's height
    (median over the torso joints) from the key frame placed on the region: correspondences
    that put the torso off the person (pairs that agree with each other on the wrong part)."""
    use = seen & torso & (put[:, 2] > 0)
    if not use.any():
        return False
    off = np.hypot(*(moved[use, :2] - put[use, :2]).T)
    return float(np.median(off)) > TORSO_OFF * max(height, 1e-9)


def body_aspect(library: Library) -> float:
    """Width over height of the body quadrangle of the head/body tracker's reference key
    frame (``bodytrack.reference_keyframe``; 0 without one)."""
    _, q = reference_keyframe(library.keyframes, library.skeleton)
    if q is None:
        return 0.0
    b = q[1]  # r_shoulder, l_shoulder, l_hip, r_hip
    width = np.hypot(*(b[0] - b[1])) + np.hypot(*(b[3] - b[2]))
    height = np.hypot(*(b[0] - b[3])) + np.hypot(*(b[1] - b[2]))
    return float(width / max(height, 1e-9))


def on_body(put: np.ndarray, body: np.ndarray, skeleton, box=None) -> np.ndarray:
    """The placed joints (J, 3) moved so that their shoulders and hips sit, on average, on the
    tracked body quadrangle's corners (4, 2: r_shoulder, l_shoulder, l_hip, r_hip;
    ``bodytrack.quadrangles``); as they were where the quadrangle was not found, or where its
    centre lies outside the frame's region ``box`` (x0, y0, x1, y1): the head/body tracker
    has left the person there, and the region is where the person is."""
    if not np.isfinite(body).all():
        return put
    if box is not None:
        cx, cy = np.asarray(body, np.float64).mean(axis=0)
        if not (box[0] <= cx <= box[2] and box[1] <= cy <= box[3]):
            return put
    idx = [skeleton.index(n) for n in BODY_CORNERS if n in skeleton.joints]
    if len(idx) != len(BODY_CORNERS):
        return put
    seen = put[idx, 2] > 0
    if not seen.any():
        return put
    out = np.array(put, np.float64)
    out[:, :2] += (body[seen] - out[idx][seen, :2]).mean(axis=0)
    return out


def build_track(results: FrameResults, library: Library, *, fps: float, video: str,
                markov: bool = False,
                keyframe_frames: dict[int, tuple[Keyframe, ...]] | None = None,
                score: str = "residual", boxes: np.ndarray | None = None,
                appearance: np.ndarray | None = None,
                quads: np.ndarray | None = None) -> Track:
    """Assemble the track: per half, the chosen key frame's transferred joints.

    With ``boxes`` (N, 4), the frames' regions of interest, a frame's transferred joints are
    blended with the chosen key frame's skeleton placed on the region (``transfer.placed``;
    with ``appearance``, where the key frame the region looks most like is not one of this
    video's own, the look-weighted mean of the PLACE_NEAREST key frames it looks most like,
    ``transfer.placed_blend``)
    by the evidence behind them: weight min(1, agreeing pairs / FIT_PAIRS) on the
    transferred joints, the rest on the placed ones (PLACED_CONFIDENCE), and with
    ``appearance`` that rest scaled by how much the region looks like a key frame
    (``fit.look_fit``): a region that looks like none gets no placed key frame. A frame whose
    key frame agrees keeps its transfer; one where nothing agrees but the region looks like
    a key frame (another person's video of the same action) gets that key frame's skeleton at
    the person's place and size instead of correspondences that disagree. (Without the look
    gate, on the accuracy report's rendered Penn players, whose regions look like none of
    the key frames (0.31-0.40) and whose transfers are good with about one agreeing pair:
    PCK@0.2 0.839 -> 0.628; with it 0.744, at 0.863 against 0.875 on the real golfers.)

    With ``quads`` (N, 2, 4, 2), the head/body tracker's quadrangles, a blended skeleton is
    moved onto the frame's body quadrangle where it was found (``on_body``; not where the
    reference's body quadrangle is narrower than MIN_BODY_ASPECT).

    ``keyframe_frames`` maps frame indices of this video to the key frames made from them
    (an upper and a lower one may share a frame):
    there the key frame's own joints are used, with provenance "keyframe".
    """
    chosen = choose_keyframes(results, library, markov, score, appearance)
    n = len(results.distances)
    n_j = len(library.skeleton.joints)
    joints = np.zeros((n, n_j, 4), np.float32)
    # how far the blended exemplars lie from their mean, x the region's height (NaN: not blended)
    spread = np.full((n, n_j), np.nan, np.float32)
    prov = np.zeros((n, n_j), np.uint8)
    halves = tuple(chosen)
    idx_of = {h: [i for i, k in enumerate(library.keyframes) if k.half == h] for h in chosen}
    # several exemplars blended where the nearest is another video's (see PLACE_NEAREST)
    own = {id(k) for ks in (keyframe_frames or {}).values() for k in ks}
    if quads is not None and body_aspect(library) < MIN_BODY_ASPECT:
        quads = None  # a strip of a template locates nothing (see MIN_BODY_ASPECT)
    for half, ch in chosen.items():
        ids = list(half_joints(library.skeleton, half))
        torso = np.isin([library.skeleton.joints[j] for j in ids], TORSO)
        weight = np.ones(n)
        if boxes is not None:
            weight = np.minimum(_chosen_pairs(results, library, ch) / FIT_PAIRS, 1.0)
            if appearance is not None:  # a region that looks like no key frame: no placing
                look_half = np.asarray(appearance, np.float64)[:, idx_of[half]]
                looks = look_fit(look_half)
                weight = 1.0 - (1.0 - weight) * looks
            else:
                looks = np.ones(n)
        half_keys = [library.keyframes[i] for i in idx_of[half]]
        blend = np.zeros(n, bool)
        if boxes is not None and appearance is not None:
            own_half = np.array([id(k) in own for k in half_keys], bool)
            finite = np.where(np.isfinite(look_half), look_half, np.inf)
            blend = np.isfinite(finite).any(axis=1) & ~own_half[np.argmin(finite, axis=1)]
        for t in np.flatnonzero(ch >= 0):
            joints[t, ids] = results.joints[t, ch[t]][ids]
            # a joint the key frame could not transfer (no correspondence at all) is no
            # observation: as "matched" at (0, 0) the fusion pulled it to the image's corner
            seen = results.joints[t, ch[t]][ids, 2] > 0
            if boxes is not None:
                k = library.keyframes[ch[t]]
                apart = None
                if blend[t]:
                    put, apart = placed_blend_spread(half_keys, boxes[t], look_half[t],
                                                     PLACE_NEAREST, PLACE_TAU)
                    apart = apart[ids] / max(boxes[t][3] - boxes[t][1], 1e-9)
                else:
                    put = placed(k, boxes[t])
                if quads is not None and blend[t]:
                    put = on_body(put, quads[t][1], library.skeleton, boxes[t])
                put = put[ids]
                if looks[t] >= 0.5 and _torso_off(joints[t, ids], put, seen, torso,
                                                  boxes[t][3] - boxes[t][1]):
                    weight[t] = min(weight[t], 1.0 - looks[t])
            if weight[t] < 1.0:
                w = np.where(seen, weight[t], 0.0)[:, None]
                joints[t, ids, :2] = w * joints[t, ids, :2] + (1 - w) * put[:, :2]
                joints[t, ids, 3] = (w[:, 0] * joints[t, ids, 3]
                                     + (1 - w[:, 0]) * PLACED_CONFIDENCE)
                if apart is not None:
                    spread[t, ids] = (1 - w[:, 0]) * np.nan_to_num(apart)
                seen = k.joints[ids, 2] > 0
                joints[t, ids, 2] = seen
            prov[t, ids] = np.where(seen, PROVENANCE.index("matched"), 0)
    for t, k in ((t, k) for t, ks in (keyframe_frames or {}).items() for k in ks):
        if 0 <= t < n:
            ids = list(half_joints(library.skeleton, k.half))
            joints[t, ids, :3] = k.joints[ids]
            joints[t, ids, 3] = 1.0
            prov[t, ids] = PROVENANCE.index("keyframe")
    chosen_arr = np.stack([chosen[h] for h in halves], axis=1).astype(np.int32)
    return Track(library.skeleton, float(fps), str(video), tuple(library.names()), halves,
                 chosen_arr, results.distances.astype(np.float32), joints, prov,
                 placed_spread=spread if np.isfinite(spread).any() else None)
