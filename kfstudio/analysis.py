"""Running the pipeline on a video file with caching: used by the CLI and the studio."""

from __future__ import annotations

import functools
from collections.abc import Callable, Collection
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .io.cache import (
    HistogramStore,
    PairSpill,
    ResultCache,
    digest,
    keyframe_digest,
    match_digest,
    video_key,
)
from .io.video import open_video
from .model import PROVENANCE, Keyframe, Library, Track
from .track.appearance import appearance_distances
from .track.bodytrack import prunable_sides, reference_keyframe, track_quadrangles
from .track.chain import refine_track_joints
from .track.config import LocaliseConfig, check_level
from .track.corrections import FusionInput
from .track.fit import Fit, confidence_factor, library_fit
from .track.keyframes import half_joints
from .track.limbs import keep_near_parents
from .track.localise import localise, templates_from_keyframes
from .track.pipeline import (
    FrameResults,
    PipelineOptions,
    build_track,
    group_settings,
    match_frames,
)
from .track.pool import memory_workers
from .track.region import (
    REGION_SOURCES,
    RegionConfig,
    Regions,
    clip_boxes,
    follow_regions,
    person_to_region,
)
from .track.region_fit import IDENTITY, adjusted, fit_correction
from .track.region_fit import RULE as FIT_RULE
from .track.spread import matched_features, matched_spread
from .track.temporal import FusionConfig, confidence_spread, fuse_joints
from .track.transfer import transfer_moves


@dataclass(frozen=True, eq=False)
class Analysis:
    video: str
    fps: float
    size: tuple[int, int]
    boxes: np.ndarray
    quads: np.ndarray | None  # (N, 2, 4, 2) head and body quadrangles (None: not tracked)
    results: FrameResults
    recomputed: tuple[str, ...]  # key frames whose matches were computed (not cached)
    regions: Regions  # the region per frame with its source and confidence
    cache_dir: str | None = None  # where track() caches its stages too (None: no cache)
    # key frames whose cached matches were kept and whose joints alone were transferred again
    # (a joint moved without changing what the matching uses)
    retransferred: tuple[str, ...] = ()
    # (N, K) how unlike each key frame each frame's region looks (track.appearance); None:
    # not measured (the key frames are then chosen by the matcher's score alone)
    appearance: np.ndarray | None = None
    # the matcher the results come from: only order structure's own cost counts agreeing
    # pairs (track.fit), so the fit's gates and the placement apply to it alone
    matcher: str = "order"
    # (N, K) the look at the regions as found, before they were fitted to the key frames'
    # look (track.region_fit); None: not fitted, ``appearance`` is that look
    fit_appearance: np.ndarray | None = None

    @property
    def fit_look(self) -> np.ndarray | None:
        """The look the library's fit measures (``track.fit``): at the regions as found,
        never at regions searched to look like the key frames (that would fit anything)."""
        return self.appearance if self.fit_appearance is None else self.fit_appearance

    def fit(self, library: Library, look: bool = True) -> Fit:
        """How ``library`` fits this video (``track.fit``): by the matcher's agreeing pairs
        and, with ``look``, by the look of the regions as found, counted only where the
        person finder found the person often enough (``Regions.found_share``)."""
        return library_fit(self.results.own_costs, self.results.n_edges, library,
                           self.fit_look if look else None, self.regions.found_share())

    def empty_frames(self) -> np.ndarray:
        """Frames whose region held no edge points in any tracked half (no distance)."""
        return np.flatnonzero(self.results.n_edges.max(axis=1) == 0)


def library_from_truth(video_path, truth_path, masks_path, specs, *, skeleton=None,
                       joint_map: dict[str, str] | None = None, notes: list | None = None
                       ) -> Library:
    """Key frames (name, frame, half) of a video whose joints are known, with only the
    person's edges when ``masks_path`` (masks.npz) is given.

    ``truth_path``: a truth.json, or labels or predictions another tool wrote (COCO
    keypoints, CVAT XML, DeepLabCut CSV, an OpenPose folder; ``io.poses``). Its joints are
    matched to ``skeleton`` (default the person) by name, ``joint_map`` (skeleton joint ->
    file joint) first; joints the file lacks are not visible, extra ones are ignored, and
    ``notes`` (a list) hears both."""
    from .io.poses import Poses, map_joints, read_poses
    from .io.truth import read_masks, read_truth
    from .model import Skeleton
    from .track.keyframes import make_keyframe

    skeleton = skeleton or Skeleton.person()
    path = Path(truth_path)
    if path.suffix == ".json" and not path.is_dir() and _is_truth(path):
        truth = read_truth(path)
        poses = Poses(tuple(truth.joint_names), np.concatenate(  # v as the truth has it
            [truth.joints, (truth.joints[..., 2:] > 0).astype(float)], axis=2))
    else:
        poses = read_poses(path)
    idx, mapping_notes = map_joints(skeleton.joints, poses.names, joint_map)
    if notes is not None:
        notes.extend(mapping_notes)
    if all(i < 0 for i in idx):
        raise ValueError(f"{truth_path}: none of its joints {list(poses.names)} match the "
                         f"skeleton's {list(skeleton.joints)}; give --joint-map")
    masks = read_masks(masks_path) if masks_path else None
    keyframes = []
    with open_video(video_path) as video:
        for name, frame, half in specs:
            if not 0 <= frame < len(video):
                raise ValueError(f"key frame {name}: frame {frame} outside 0..{len(video) - 1}")
            if frame >= poses.n_frames:
                raise ValueError(f"key frame {name}: {truth_path} has no joints for frame "
                                 f"{frame}")
            joints = np.zeros((len(idx), 3))
            for k, i in enumerate(idx):
                if i >= 0:
                    joints[k] = poses.joints[frame, i, :3]
            keyframes.append(make_keyframe(
                video[frame], joints, name=name, half=half, skeleton=skeleton,
                source=Path(video_path).name, frame=frame,
                mask=None if masks is None else masks[frame]))
    return Library(skeleton, tuple(keyframes))


def _is_truth(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8") as fh:
            return '"kfstudio-truth"' in fh.read(4096)
    except (OSError, UnicodeDecodeError):
        return False


def phase_library(video_path, truth_path, masks_path=None, phases=(0, 1 / 3, 2 / 3, 1)):
    """Upper and lower key frames at phases of the stroke that starts at the first event and
    ends as long before the last frame as it starts after the first (a rendered stroke)."""
    from .io.truth import read_truth

    truth = read_truth(truth_path)
    start = truth.events[0][0] if truth.events else 0
    end = truth.n_frames - 1 - start
    if end <= start:
        start, end = 0, truth.n_frames - 1
    frames = [int(round(start + f * (end - start))) for f in phases]
    specs = [(f"{half}_{i}", f, half) for half in ("upper", "lower")
             for i, f in enumerate(frames)]
    return library_from_truth(video_path, truth_path, masks_path, specs)


OWN_PIXELS = 4.0  # mean difference (grey levels) under which a crop is this frame: re-encoding
# gives about 2, the neighbouring frame 5-10; a miss only costs the frame its known joints


def own_keyframes(library: Library, video_path) -> dict[int, tuple[Keyframe, ...]]:
    """Key frames taken from this video, by frame index (their boxes and joints are known);
    an upper- and a lower-body key frame may share a frame.

    A key frame belongs to the video when its source has the video's file name and its crop
    is what the video shows there: cameras and tools reuse names (video.mp4, GX010001.MP4),
    and taking another video's frame for a key frame would paste its joints in."""
    name = Path(video_path).name
    candidates = [k for k in library.keyframes
                  if k.source and Path(k.source).name == name and not k.mirrored]
    out: dict[int, tuple[Keyframe, ...]] = {}
    if not candidates:
        return out
    with open_video(video_path) as video:
        for k in candidates:
            if 0 <= k.frame < len(video) and _shows_crop(video[k.frame], k):
                out[k.frame] = out.get(k.frame, ()) + (k,)
    return out


def _shows_crop(image: np.ndarray, k: Keyframe) -> bool:
    if k.crop is None or k.crop.size == 0:
        return True  # nothing to compare: trust the name
    x0, y0 = (max(int(round(v)), 0) for v in k.box[:2])
    h, w = k.crop.shape[:2]
    seen = image[y0 : y0 + h, x0 : x0 + w]
    if seen.shape != k.crop.shape:
        return False
    return float(np.mean(np.abs(seen.astype(np.int16) - k.crop.astype(np.int16)))) < OWN_PIXELS


CHAIN_VERSIONS = 4  # chain-pass results kept per frame in the cache (undo finds them)
MOTION_VERSIONS = 8  # the fusion's motions kept per frame, likewise (two measurements a run)
MOTION_FORMAT = "lk-ring-1"  # how those motions are measured (track.flow); part of their key
# how the fusion combines its inputs (track.temporal), part of its result's key: a cached
# fusion of an earlier release is not taken for this one's
FUSE_FORMAT = "line-2"

# Regions and quadrangles are rounded to 1/100 px, and a cached match is reused only where
# they are exactly as they were: a cached run gives exactly what a fresh one does, and an
# anchor's far reach below 0.005 px recomputes nothing.
ROUND = 2


def analyse(video_path, library: Library, options: PipelineOptions | None = None, *,
            workers: int = 1, cache_dir=None, config: LocaliseConfig | None = None,
            progress: Callable[[str, int, int], None] | None = None,
            partial: Callable[[list, np.ndarray, list], None] | None = None,
            boxes: np.ndarray | None = None, user_boxes: dict[int, tuple] | None = None,
            user_regions: dict[int, tuple] | None = None,
            region: RegionConfig | None = None,
            region_keyframes: Collection[int] | None = None,
            keep_histograms: bool = False) -> Analysis:
    """Follow the person's region, track head and body (when pruning), then match every
    frame to every key frame (cached per key frame).

    The region (``track.region``): anchored at the video's own key frames and at
    ``user_boxes`` (frame -> person box x0, y0, x1, y1, as drawn or from a COCO bbox),
    and at ``user_regions`` (frame -> region of interest, as drawn in the studio), found by
    the person detector elsewhere, fused over time by median flow. ``region_keyframes``:
    the frames whose own key frames anchor it (None: all; the studio pins them,
    ``track.region.anchoring_frames``).
    ``boxes`` (N, 4): regions of interest from elsewhere for every frame (reference joints
    in an evaluation) instead; torso-anchored like the key frames' (``body_box``).

    Each frame's region is compared with every key frame's crop (``track.appearance``:
    ``Analysis.appearance``, cached), which chooses the key frame where none agrees.

    ``progress(stage, done, total)`` reports every stage ("region", "body", "appearance",
    "match");
    ``partial(frames, distances, columns)`` receives the distances (len(frames),
    len(columns)) of the key frames being computed as chunks finish (the studio fills its
    curves with it); an exception raised by either cancels the run.

    ``keep_histograms`` (with a cache): the frames' type histograms are kept in it too
    (``io.cache.HistogramStore``, about 1 MB a frame), so that a key frame added later is
    matched without building them again (the studio's re-run after an edit)."""
    options = options or PipelineOptions()
    config = config or LocaliseConfig()
    with open_video(video_path) as video:
        fps, size = video.fps, video.size
        workers = memory_workers(workers, size)  # large frames: fewer processes
        cache = ResultCache(cache_dir, video_path) if cache_dir else None
        anchors = {int(f): (person_to_region(b)[0], "user") for f, b in (user_boxes or {}).items()}
        anchors.update({int(f): (np.asarray(b, np.float64), "user")
                        for f, b in (user_regions or {}).items()})
        regions = _regions(video, library, cache, boxes, anchors, region, progress,
                           region_keyframes)
        quads = None
        if options.prune:
            quad_key = digest("quads", regions.boxes.round(2), repr(config),
                              _quads_reference(library))
            quads = cache.load_array("quads", quad_key) if cache else None
            if quads is None:
                quads = track_quadrangles(_counted(video, "body", progress), regions.boxes,
                                          library.keyframes, library.skeleton, config)
                quads = np.round(quads, ROUND)
                if cache:
                    cache.save_array("quads", quad_key, quads)
        regions = replace(regions, boxes=np.round(regions.boxes, ROUND))
        look = _look(video, regions.boxes, library, cache, progress)
        fit_look = (None if regions.before_fit is None else
                    _look(video, np.round(regions.before_fit, ROUND), library, cache, progress))
    store = HistogramStore(cache) if cache and keep_histograms else None
    results, recomputed, again = _match(video_path, library, options, regions.boxes, quads,
                                        cache, workers, config, progress, partial, store)
    names = library.names()
    return Analysis(str(video_path), fps, size, regions.boxes, quads, results,
                    tuple(names[i] for i in recomputed), regions,
                    None if cache_dir is None else str(cache_dir),
                    tuple(names[i] for i in again if i not in recomputed), look,
                    options.matcher, fit_look)


def _look(video, boxes: np.ndarray, library: Library, cache, progress) -> np.ndarray:
    """(N, K) appearance distances of the regions ``boxes`` to the key frames (cached)."""
    key = digest("appearance", boxes, _crops_digest(library))
    look = cache.load_array("appearance", key) if cache else None
    if look is None or look.shape != (len(video), len(library.keyframes)):
        look = appearance_distances(_counted(video, "appearance", progress), boxes, library)
        if cache:
            cache.save_array("appearance", key, look)
    return look


def _quads_reference(library: Library) -> str:
    """What the head/body quadrangles take from the library: its reference key frame (box,
    joints, crop; ``bodytrack.reference_keyframe``) and skeleton. Without it in their key,
    a library with another reference on the same regions (a merged library's, whose first
    key frame is another person's) got the quadrangles tracked from the other's colours."""
    ref, _ = reference_keyframe(library.keyframes, library.skeleton)
    if ref is None:
        return ""
    return digest(keyframe_digest(ref, ""), ref.crop, library.skeleton)


def _crops_digest(library: Library) -> list:
    """What the look depends on in a library: its key frames' crops."""
    return [None if k.crop is None else digest(k.crop) for k in library.keyframes]


def _counted(video, stage: str, progress):
    n = len(video)
    for t, image in enumerate(video):
        yield image
        if progress and (t % 10 == 9 or t == n - 1):
            progress(stage, t + 1, n)


def _regions(video, library, cache, boxes, user, config, progress,
             region_keyframes=None) -> Regions:
    n, size = len(video), video.size
    if boxes is not None:
        boxes = np.asarray(boxes, dtype=np.float64)
        if boxes.shape != (n, 4) or not np.all(np.isfinite(boxes)):
            raise ValueError(f"boxes must be finite with shape ({n}, 4) for {video.path}, "
                             f"got {boxes.shape}")
        return Regions(clip_boxes(boxes, size), np.full(n, REGION_SOURCES.index("user"),
                                                        np.uint8), np.ones(n))
    config = config or RegionConfig()
    anchors = {f: (np.asarray(ks[0].box, float), "keyframe")
               for f, ks in own_keyframes(library, video.path).items()
               if region_keyframes is None or f in region_keyframes}
    for f, anchor in user.items():
        if not 0 <= f < n:
            raise ValueError(f"a box is given for frame {f}, outside 0..{n - 1}")
        if not np.all(np.isfinite(anchor[0])):
            raise ValueError(f"the box given for frame {f} is not finite: {anchor[0]}")
        anchors[f] = anchor  # the user's box wins over a key frame's
    # the refit is not the tracker's: its switch keys the refit alone (``_refit``)
    key = digest("regions", sorted((f, a[0].round(2).tolist(), a[1])
                                   for f, a in anchors.items()), repr(replace(config, refit=True)))

    def fallback() -> np.ndarray:  # nothing observed the person: the key-frame templates
        templates = templates_from_keyframes(library.keyframes, library.skeleton)
        return localise(iter(video), templates)[0]

    if cache:
        hit = cache.load_array("regions", key)
        if hit is not None and hit.shape == (n, 7):  # an earlier release's (6): found again
            return _refit(video, Regions(hit[:, :4], hit[:, 4].astype(np.uint8), hit[:, 5],
                                         searched=hit[:, 6] > 0),
                          library, cache, key, config, anchors, progress)
    tick = (lambda done, total: progress("region", done, total)) if progress else None
    regions = follow_regions(iter(video), size, anchors, config=config, fallback=fallback,
                             progress=tick, n_frames=n, reread=lambda: iter(video))
    if cache and (regions.source != REGION_SOURCES.index("template")).all():
        cache.save_array("regions", key, np.column_stack(
            [regions.boxes, regions.source, regions.confidence, regions.searched]))
    return _refit(video, regions, library, cache, key, config, anchors, progress)


def _refit(video, regions: Regions, library: Library, cache, key: str, config: RegionConfig,
           anchors: dict, progress) -> Regions:
    """Unanchored regions brought to the key frames' look (``track.region_fit``; cached by
    the regions and the key frames' crops): anchored ones are in their convention already."""
    if (anchors or not config.refit
            or (regions.source == REGION_SOURCES.index("template")).any()):
        return regions
    fit_key = digest("refit", key, _crops_digest(library), FIT_RULE)
    hit = cache.load_array("refit", fit_key) if cache else None
    if hit is not None:
        fitted = tuple(float(v) for v in hit)
    else:
        tick = (lambda done, total: progress("region fit", done, total)) if progress else None
        fitted = fit_correction(lambda t: video[t], regions.boxes, library, progress=tick)
        if cache:
            cache.save_array("refit", fit_key, np.array(fitted))
    if fitted == IDENTITY:  # the frames did not agree on one: the regions as found
        return regions
    boxes = clip_boxes(adjusted(regions.boxes, fitted), video.size)
    return replace(regions, boxes=boxes, fitted=fitted, before_fit=regions.boxes)


def _match(video_path, library, options, boxes, quads, cache, workers, config, progress,
           partial, histograms=None):
    """Every frame against every key frame; cached rows are reused where the frame's region
    (and quadrangles) did not move, so a new anchor recomputes only the frames it moved, and
    a key frame whose joints alone changed (not what its matching uses: ``match_digest``)
    keeps its matches and has its joints transferred again from the cached correspondences.
    Returns the results, the key frames matched anew and those transferred again."""
    n = len(boxes)
    k_all, n_j = len(library.keyframes), len(library.skeleton.joints)
    dist = np.full((n, k_all), np.inf)
    own = np.full((n, k_all), np.inf)
    joints = np.zeros((n, k_all, n_j, 4))
    n_edges = np.zeros((n, 2), np.int64)
    keys, pruned = _match_keys(library, options, config, quads is not None)
    joint_keys = [keyframe_digest(k, options) for k in library.keyframes]
    loaded: set[int] = set()  # key frames whose cached correspondences the cache keeps
    stale: dict[int, np.ndarray] = {}
    moved_joints = []
    for i, key in enumerate(keys):
        hit = cache.load_keyframe(key, n) if cache else None
        if hit is None:
            stale[i] = np.arange(n)
            continue
        d_i, o_i, j_i, j_key, e_i, old_boxes, old_quads, p_i = hit
        if not _usable(p_i, library.keyframes[i], old_boxes.shape == boxes.shape):
            stale[i] = np.arange(n)  # a damaged or foreign entry: matched again
            continue
        dist[:, i], own[:, i], n_edges = d_i, o_i, e_i
        loaded.add(i)
        if j_i.shape == joints[:, i].shape:
            joints[:, i] = j_i
        else:  # another skeleton: every frame's joints are transferred again
            j_key = ""
        moved = (old_boxes != boxes).any(axis=1)
        if pruned[i]:
            if old_quads is None or old_quads.shape != quads.shape:
                moved[:] = True
            else:
                same = (old_quads == quads) | (np.isnan(old_quads) & np.isnan(quads))
                moved |= ~same.reshape(n, -1).all(axis=1)
        if moved.any():
            stale[i] = np.flatnonzero(moved)
        if j_key != joint_keys[i]:  # the same matches, other joints: transfer them again
            moved_joints.append(i)
            ids = half_joints(library.skeleton, library.keyframes[i].half)
            for f, p in enumerate(p_i):
                if p is not None and not moved[f]:
                    joints[f, i] = transfer_moves(library.keyframes[i], p[0], p[1], ids)
        del p_i, hit  # a long video's correspondences are not held (reloaded to save)
    groups: dict[bytes, list[int]] = {}
    for i, frames in stale.items():
        groups.setdefault(frames.tobytes(), []).append(i)
    total = sum(len(stale[ids[0]]) for ids in groups.values())
    done = [0]

    def tick(k: int) -> None:
        done[0] += k
        if progress:
            progress("match", done[0], total)

    # the correspondences are only for the cache (to transfer moved joints again): spilled
    # to disk chunk by chunk, so that a long video's never are all in memory
    spill = PairSpill() if cache and stale else None
    try:
        for ids in groups.values():
            frames = stale[ids[0]]

            def chunk(fr, res, ids=ids) -> None:
                if spill:
                    for col, i in enumerate(ids):
                        spill.add(i, fr, [r[4][col] for r in res])
                if partial:
                    partial(fr, np.stack([r[0] for r in res]), ids)

            res = match_frames(functools.partial(open_video, str(video_path)), library, boxes,
                               options, frames=frames.tolist(), workers=workers, quads=quads,
                               progress=tick, partial=chunk, only=ids, keep_pairs=False,
                               histograms=histograms)
            cols = sorted({1 if library.keyframes[i].half == "lower" else 0 for i in ids})
            n_edges[np.ix_(frames, cols)] = res.n_edges[:, cols]  # only the halves matched
            for col, i in enumerate(ids):
                dist[frames, i] = res.distances[:, col]
                own[frames, i] = res.own_costs[:, col]
                joints[frames, i] = res.joints[:, col]
        if cache:
            for i in sorted(set(stale) | set(moved_joints)):  # one key frame's pairs at a time
                old = cache.load_keyframe(keys[i], n) if i in loaded else None
                if i in loaded and old is None:
                    continue  # evicted meanwhile: not saved, the next run matches it again
                pairs = old[7] if old is not None else [None] * n
                if spill:
                    spill.take(i, pairs)
                cache.save_keyframe(keys[i], dist[:, i], own[:, i], joints[:, i],
                                    joint_keys[i], n_edges, boxes, quads, pairs)
    finally:
        if spill:
            spill.close()
    return FrameResults(dist, own, joints, n_edges), sorted(stale), moved_joints


def _match_keys(library: Library, options: PipelineOptions, config: LocaliseConfig,
                quads: bool) -> tuple[list[str], list[bool]]:
    """Each key frame's cache key of its matches, and whether it is pruned (``quads``:
    the run has head/body quadrangles)."""
    # pruned matches depend on the quadrangles' reference key frame and parameters beyond
    # the per-frame quadrangles that the cache compares
    quad_digest = digest(_quads_reference(library), repr(config)) if quads else ""
    shared = group_settings(library, options)  # a key frame matches as its half's group does
    sides = [_prune_sides(k, library, options) for k in library.keyframes]
    # only pruned key frames depend on the quadrangles
    pruned = [quads and s is not None for s in sides]
    keys = [digest(match_digest(k, options, s), quad_digest if p else "", repr(shared[k.half]))
            for k, s, p in zip(library.keyframes, sides, pruned, strict=True)]
    return keys, pruned


def cached_keyframes(video_path, library: Library, options: PipelineOptions | None = None,
                     cache_dir=None, config: LocaliseConfig | None = None) -> int:
    """How many of the library's key frames have matches on this video in the cache (a run
    may still match some of their frames again, where the region moved)."""
    if cache_dir is None or not library.keyframes:
        return 0
    options = options or PipelineOptions()
    keys, _ = _match_keys(library, options, config or LocaliseConfig(), options.prune)
    folder = Path(cache_dir) / video_key(video_path)
    return sum((folder / f"kf-{key}.npz").exists() for key in keys)


def _usable(pairs: list, k: Keyframe, same_frames: bool) -> bool:
    """Whether cached correspondences fit the key frame (indices of its points)."""
    n = len(k.edges)
    return same_frames and all(p is None or len(p[0]) == 0
                               or (int(p[0].min()) >= 0 and int(p[0].max()) < n)
                               for p in pairs)


def _prune_sides(k: Keyframe, library: Library, options: PipelineOptions) -> np.ndarray | None:
    """The quadrangle sides of a key frame's points that pruning uses (what its matches take
    from its joints), None where nothing is pruned (as ``PreparedLibrary`` decides)."""
    if not options.prune or k.half not in ("upper", "whole"):
        return None
    return prunable_sides(k, library.skeleton, options.prune_tolerance)


def track(analysis: Analysis, library: Library, markov: bool = False,
          score: str = "residual", level: str = "full",
          config: LocaliseConfig | None = None, fuse: bool = True,
          fusion: FusionConfig | None = None, workers: int = 1,
          progress: Callable[[str, int, int], None] | None = None,
          fit_weight: bool = True, place: bool = True) -> Track:
    """The track of an analysed video; ``level`` chain or full smooths the transferred
    joints with the chain prior (full: with colour) across ``workers`` processes; ``fuse``
    then fuses each joint over time with its optical flow (``track.temporal``).
    ``progress(stage, done, total)`` reports the stages "chain" and "fuse" (total: the
    frames recomputed, 0 when the cache held them all). With ``analysis.cache_dir`` both
    stages are cached: the chain pass per frame, the fusion as a whole.

    ``place`` (default): where a frame's key frames do not agree with it (another person's
    video), its key frame is the one its region looks like (``analysis.appearance``) and
    its joints that key frame's skeleton placed on the region (``pipeline.build_track``;
    several key frames blended where the nearest is another video's, and moved onto the
    tracked body quadrangle where the head/body tracker found it); the fit counts the look
    too (``track.fit``). Off: the matcher's choice and transfer
    alone, as before (docs/cross-person.md compares the two)."""
    check_level(level)
    place = place and analysis.matcher == "order"  # agreeing pairs mean nothing elsewhere
    workers = memory_workers(workers, analysis.size)
    t = build_track(analysis.results, library, fps=analysis.fps, video=analysis.video,
                    markov=markov, keyframe_frames=own_keyframes(library, analysis.video),
                    score=score, boxes=analysis.boxes if place else None,
                    appearance=analysis.appearance if place else None,
                    quads=analysis.quads if place else None)
    cache = ResultCache(analysis.cache_dir, analysis.video) if analysis.cache_dir else None
    if level in ("chain", "full"):
        tick = (lambda done, total: progress("chain", done, total)) if progress else None
        smoothed = _chain_pass(analysis, t, library, config or LocaliseConfig(), level,
                               workers, tick, cache)
        t = replace(t, joints=smoothed.astype(np.float32), meta=dict(t.meta))
    # how the library fits this video (track.fit); with ``fit_weight`` a matched joint counts
    # less, and says so in its confidence, where the frame's key frames do not agree
    fit = analysis.fit(library, look=place)
    if fit_weight:
        matched = t.provenance == PROVENANCE.index("matched")
        joints = t.joints.copy()
        joints[:, :, 3] *= np.where(matched, confidence_factor(fit.per_frame)[:, None], 1.0)
        t = replace(t, joints=joints, meta=dict(t.meta))
    if fuse:
        fusion = fusion or FusionConfig()
        spread = _matched_spread(analysis, library, t, fusion)
        if t.placed_spread is not None:  # blended exemplars that disagree: a guess, said so
            base = spread if spread is not None else confidence_spread(t.joints, fusion)
            extra = np.nan_to_num(t.placed_spread)
            spread = np.sqrt(base**2 + extra**2)
        key = digest("fuse", FUSE_FORMAT, t.joints, t.provenance, analysis.boxes, repr(fusion),
                     spread)
        hit = cache.load_array("fuse", key) if cache else None
        if hit is None or hit.shape != t.joints.shape:
            passes = fusion.iterations + (2 if fusion.track_coefficients is not None else 0)
            memo = _MotionMemo(cache, fusion, len(t.joints)) if cache else None
            with open_video(analysis.video) as reader:  # one reader for every pass
                frames, frame_range = _frame_passes(len(t.joints), passes, "fuse", progress,
                                                    reader)
                hit, _ = fuse_joints(frames, t.joints, t.provenance, analysis.boxes, fusion,
                                     spread=spread, frame_range=frame_range, motions=memo)
            if memo:
                memo.save()
            if progress:  # the anchored tracks read only the frames near anchors
                progress("fuse", len(t.joints), len(t.joints))
            if cache:
                cache.save_array("fuse", key, hit.astype(np.float32))
        elif progress:
            progress("fuse", 0, 0)  # nothing to recompute
        # kept so that a correction fuses only the frames near it again (track.corrections)
        given = FusionInput(t.joints, t.provenance, analysis.boxes, fusion, spread, library,
                            analysis.size)
        t = replace(t, joints=hit.astype(np.float32), meta=dict(t.meta), fusion_input=given)
    # a point stays near its parent and inside the image (track.limbs)
    free = t.provenance == PROVENANCE.index("matched")
    kept, moved = keep_near_parents(t.joints, library, analysis.size, free)
    t = replace(t, joints=kept.astype(np.float32), meta=dict(t.meta))
    regions = analysis.regions
    t.meta.update({"width": analysis.size[0], "height": analysis.size[1], "localise": level,
                   "kept_near_parent": int(moved.sum()),
                   "fused": bool(fuse), "boxes": np.round(analysis.boxes, 2).tolist(),
                   "region_source": regions.source_names(),
                   "region_confidence": np.round(regions.confidence, 3).tolist(),
                   "empty_frames": analysis.empty_frames().tolist(),
                   "fit": {"share": round(fit.share, 4), "verdict": fit.verdict,
                           "message": fit.message(),
                           "person_found": None if fit.found is None else round(fit.found, 4),
                           "per_frame": np.round(fit.per_frame, 3).tolist()}})
    if regions.fitted is not None:  # the regions' scale and shift (track.region_fit)
        t.meta["region_fit"] = [round(v, 4) for v in regions.fitted]
    if analysis.quads is not None:
        q = np.round(analysis.quads, 2)
        t.meta["quads"] = [[r.tolist() if np.isfinite(r).all() else None for r in f]
                           for f in q]  # None: the region was not found in that frame
    return t


def _chain_pass(analysis: Analysis, t: Track, library: Library, config: LocaliseConfig,
                level: str, workers: int, tick, cache) -> np.ndarray:
    """The chain pass, cached per frame: a frame is recomputed only when its inputs (its
    transferred joints, chosen key frames, provenance, region) or anything shared (the key
    frames, parameters, level) changed; frames are independent and seeded by index, so a
    cached frame is exactly what a fresh run gives. Results are stored by the digest of their
    inputs, several versions per frame, so undoing an edit recomputes nothing."""
    n = len(t.joints)
    shared = digest("chain", level, repr(config), t.halves, library.skeleton)
    kf = [digest(keyframe_digest(k, ""), k.patches if k.patches is not None else np.zeros(0))
          for k in library.keyframes]
    frame_keys = [bytes.fromhex(digest(
        f, t.joints[f], t.provenance[f], analysis.boxes[f],
        *[kf[c] if c >= 0 else "" for c in t.chosen[f].tolist()])) for f in range(n)]
    # content-addressed: every frame's result under the digest of its inputs, earlier
    # versions kept (up to CHAIN_VERSIONS per frame), so undoing an edit finds its frames
    hit = cache.load_arrays("chain", shared) if cache else None
    store: dict[bytes, np.ndarray] = {}
    if hit is not None and "keys" in hit and hit["joints"].shape[1:] == t.joints.shape[1:]:
        store = {k.tobytes(): j for k, j in zip(hit["keys"], hit["joints"], strict=True)}
    out = np.array(t.joints, dtype=np.float64)
    todo = []
    for f, key in enumerate(frame_keys):
        if key in store:
            out[f] = store[key]
        else:
            todo.append(f)
    if todo:
        fresh = refine_track_joints(functools.partial(open_video, analysis.video), t.joints,
                                    t.chosen, t.halves, t.provenance, library, analysis.boxes,
                                    config, colour=level == "full", workers=workers,
                                    progress=tick, frames=todo)
        out[todo] = fresh[todo]
        if cache:
            for f in todo:
                store[frame_keys[f]] = out[f]
            keep = list(store)[-CHAIN_VERSIONS * n:]  # dicts keep insertion order: newest last
            cache.save_arrays("chain", shared,
                              keys=np.frombuffer(b"".join(keep), np.uint8).reshape(len(keep), -1),
                              joints=np.stack([store[k] for k in keep]))
    elif tick:
        tick(0, 0)  # nothing to recompute
    return out


class _MotionMemo:
    """The fusion's motions (``track.temporal.MotionMemo``, both measurements) in the cache:
    each step under the digest of what it was measured at (frame, joints, region height),
    several versions per step, so that an edit re-tracks only the frames near the joints it
    moved and undoing it re-tracks nothing. A step taken from it is exactly the one
    measured."""

    def __init__(self, cache: ResultCache, config, n: int):
        self.cache, self.n = cache, n
        self.key = digest("motion", MOTION_FORMAT, repr(config), n)
        self.steps: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self.added = 0
        hit = cache.load_arrays("motion", self.key)
        if hit is not None and {"keys", "u", "q"} <= set(hit) \
                and len(hit["keys"]) == len(hit["u"]) == len(hit["q"]):
            self.steps = {k.tobytes(): (u, q)
                          for k, u, q in zip(hit["keys"], hit["u"], hit["q"], strict=True)}

    @staticmethod
    def _step_key(t: int, points: np.ndarray, height: float) -> bytes:
        return bytes.fromhex(digest(t, np.asarray(points, np.float64), float(height)))

    def get(self, t: int, points: np.ndarray, height: float):
        key = self._step_key(t, points, height)
        hit = self.steps.pop(key, None)
        if hit is not None and hit[0].shape == (len(points), 2):
            self.steps[key] = hit  # used now: the newest, the last to go
            return hit
        return None

    def put(self, t: int, points: np.ndarray, height: float, u: np.ndarray,
            q: np.ndarray) -> None:
        self.steps[self._step_key(t, points, height)] = (np.array(u), np.array(q))
        self.added += 1

    def save(self) -> None:
        if not self.added or not self.steps:
            return
        keep = list(self.steps)[-MOTION_VERSIONS * self.n:]  # insertion order: newest last
        self.cache.save_arrays(
            "motion", self.key, keys=np.frombuffer(b"".join(keep), np.uint8).reshape(
                len(keep), -1), u=np.stack([self.steps[k][0] for k in keep]),
            q=np.stack([self.steps[k][1] for k in keep]))


def _frame_passes(n: int, passes: int, stage: str, progress, reader):
    """Two callables over the frames of ``reader`` (an open VideoReader: opening one
    decodes the video to count its frames, so every pass reads this one) for
    ``fuse_joints``: a fresh iterator over all of them each time, and one over frames
    start..stop-1; ``progress(stage, done, n)`` rises once from 0 to n over ``passes``
    readings of the video in all."""
    read = [0]
    reads = max(passes, 1) * n

    def frame_range(start: int, stop: int):
        for i in range(start, min(stop, len(reader))):
            read[0] += 1  # counted when read (a pass may stop taking frames at its end)
            if progress and (read[0] % 10 == 0 or read[0] == reads):
                progress(stage, min(n, n * read[0] // reads), n)
            yield reader[i]

    return (lambda: frame_range(0, len(reader))), frame_range


def _matched_spread(analysis: Analysis, library: Library, t: Track,
                    fusion: FusionConfig) -> np.ndarray | None:
    """(N, J) each matched joint's spread from the matcher's evidence (``track.spread``),
    or None where the fusion takes the fixed spread."""
    if fusion.matched_coefficients is None:
        return None
    r = analysis.results
    heights = analysis.boxes[:, 3] - analysis.boxes[:, 1]
    features = matched_features(r.distances, r.own_costs, r.n_edges, r.joints, library,
                                np.asarray(t.chosen), t.halves, t.joints, heights)
    return matched_spread(features, fusion.matched_coefficients)
