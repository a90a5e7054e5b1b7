"""Running the pipeline on a video file with caching: used by the CLI and the studio."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .io.cache import ResultCache, digest, keyframe_digest
from .io.video import open_video
from .model import Keyframe, Library, Track
from .track.bodytrack import reference_keyframe, track_quadrangles
from .track.chain import refine_track_joints
from .track.config import LocaliseConfig, check_level
from .track.localise import localise, templates_from_keyframes
from .track.pipeline import (
    FrameResults,
    PipelineOptions,
    build_track,
    match_frames,
    score_table,
)
from .track.recognise import detect_strokes, find_minima, stroke_length


@dataclass(frozen=True, eq=False)
class Analysis:
    video: str
    fps: float
    size: tuple[int, int]
    boxes: np.ndarray
    quads: np.ndarray | None  # (N, 2, 4, 2) head and body quadrangles (None: not tracked)
    results: FrameResults
    recomputed: tuple[str, ...]  # key frames whose matches were computed (not cached)


def library_from_truth(video_path, truth_path, masks_path, specs) -> Library:
    """Key frames (name, frame, half) of a video whose joints are known (truth.json), with
    only the person's edges when ``masks_path`` (masks.npz) is given."""
    from .io.truth import read_masks, read_truth
    from .model import Skeleton
    from .track.keyframes import make_keyframe

    truth = read_truth(truth_path)
    masks = read_masks(masks_path) if masks_path else None
    skeleton = Skeleton.person()
    if tuple(truth.joint_names) != skeleton.joints:
        raise ValueError(f"{truth_path}: joints {list(truth.joint_names)} are not kfstudio's "
                         f"{list(skeleton.joints)}")
    keyframes = []
    with open_video(video_path) as video:
        for name, frame, half in specs:
            if not 0 <= frame < len(video):
                raise ValueError(f"key frame {name}: frame {frame} outside 0..{len(video) - 1}")
            keyframes.append(make_keyframe(
                video[frame], truth.joints[frame], name=name, half=half, skeleton=skeleton,
                source=Path(video_path).name, frame=frame,
                mask=None if masks is None else masks[frame]))
    return Library(skeleton, tuple(keyframes))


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


def analyse(video_path, library: Library, options: PipelineOptions | None = None, *,
            workers: int = 1, cache_dir=None, config: LocaliseConfig | None = None,
            progress: Callable[[str, int, int], None] | None = None,
            partial: Callable[[list, np.ndarray, list], None] | None = None,
            boxes: np.ndarray | None = None) -> Analysis:
    """Localise, track head and body (when pruning), then match every frame to every key
    frame (cached per key frame).

    ``boxes`` (N, 4): regions of interest from elsewhere (a person detector, or reference
    joints in an evaluation) instead of the template localiser; torso-anchored like the key
    frames' (``track.keyframes.body_box``).

    ``partial(frames, distances, columns)`` receives the distances (len(frames), len(columns))
    of the key frames being computed as chunks finish (the studio fills its curves with it);
    an exception raised by ``progress`` or ``partial`` cancels the run."""
    options = options or PipelineOptions()
    config = config or LocaliseConfig()
    with open_video(video_path) as video:
        n, fps, size = len(video), video.fps, video.size
        cache = ResultCache(cache_dir, video_path) if cache_dir else None
        known = {f: ks[0].box for f, ks in own_keyframes(library, video_path).items()}
        given = boxes is not None
        if given:
            boxes = np.asarray(boxes, dtype=np.float64)
            if boxes.shape != (n, 4) or not np.all(np.isfinite(boxes)):
                raise ValueError(f"boxes must be finite with shape ({n}, 4) for {video_path}, "
                                 f"got {boxes.shape}")
            loc_key = digest("given", boxes.round(3).tobytes())
        else:
            loc_key = digest("loc", *[keyframe_digest(k, "") for k in library.keyframes],
                             sorted(known.items()))
            boxes = cache.load_array("boxes", loc_key) if cache else None
        if boxes is None:
            templates = templates_from_keyframes(library.keyframes, library.skeleton)
            boxes, _ = localise(iter(video), templates, known)
            if cache:
                cache.save_array("boxes", loc_key, boxes)
        quads = None
        if options.prune:
            quad_key = digest("quads", loc_key, repr(config))
            quads = cache.load_array("quads", quad_key) if cache else None
            if quads is None:
                quads = track_quadrangles(iter(video), boxes, library.keyframes,
                                          library.skeleton, config)
                if cache:
                    cache.save_array("quads", quad_key, quads)
    k_all, n_j = len(library.keyframes), len(library.skeleton.joints)
    dist = np.full((n, k_all), np.inf)
    own = np.full((n, k_all), np.inf)
    joints = np.zeros((n, k_all, n_j, 4))
    n_edges = np.zeros((n, 2), np.int64)
    # Pruned matches depend on the quadrangles: their key holds what the quadrangle tracker
    # depends on apart from the boxes (its reference key frame and parameters). Like the
    # boxes, the localisation is not keyed by every key frame, so that editing one key frame
    # recomputes only its matches.
    quad_digest = ""
    if quads is not None:
        ref, _ = reference_keyframe(library.keyframes, library.skeleton)
        quad_digest = digest(keyframe_digest(ref, "") if ref else "", repr(config))
    # given boxes key the matches too (they may differ from the localiser's entirely)
    box_digest = [loc_key] if given else []
    keys = [digest(keyframe_digest(k, options), quad_digest, *box_digest)
            for k in library.keyframes]
    todo = []
    for i, key in enumerate(keys):
        hit = cache.load_keyframe(key, n) if cache else None
        if hit is None:
            todo.append(i)
        else:
            dist[:, i], own[:, i], joints[:, i], n_edges = hit
    if todo:
        sub = Library(library.skeleton, tuple(library.keyframes[i] for i in todo))
        done = [0]

        def tick(k: int) -> None:
            done[0] += k
            if progress:
                progress("match", done[0], n)

        def chunk(frames, results) -> None:
            if partial:
                partial(frames, np.stack([r[0] for r in results]), todo)

        res = match_frames(video_path, sub, boxes, options, workers=workers, quads=quads,
                           progress=tick, partial=chunk)
        for col, i in enumerate(todo):
            dist[:, i], own[:, i], joints[:, i] = (res.distances[:, col], res.own_costs[:, col],
                                                   res.joints[:, col])
            if cache:
                cache.save_keyframe(keys[i], res.distances[:, col], res.own_costs[:, col],
                                    res.joints[:, col], res.n_edges)
        n_edges = res.n_edges
    return Analysis(str(video_path), fps, size, boxes, quads,
                    FrameResults(dist, own, joints, n_edges),
                    tuple(library.keyframes[i].name for i in todo))


def track(analysis: Analysis, library: Library, markov: bool = False,
          score: str = "residual", level: str = "full",
          config: LocaliseConfig | None = None) -> Track:
    """The track of an analysed video; ``level`` chain or full smooths the transferred
    joints with the chain prior (full: with colour), reading the video once more."""
    check_level(level)
    t = build_track(analysis.results, library, fps=analysis.fps, video=analysis.video,
                    markov=markov, keyframe_frames=own_keyframes(library, analysis.video),
                    score=score)
    if level in ("chain", "full"):
        with open_video(analysis.video) as video:
            smoothed = refine_track_joints(iter(video), t.joints, t.chosen, t.halves,
                                           t.provenance, library, analysis.boxes,
                                           config or LocaliseConfig(), colour=level == "full")
        t = replace(t, joints=smoothed.astype(np.float32), meta=dict(t.meta))
    t.meta.update({"width": analysis.size[0], "height": analysis.size[1], "localise": level,
                   "boxes": np.round(analysis.boxes, 2).tolist()})
    if analysis.quads is not None:
        t.meta["quads"] = np.round(analysis.quads, 2).tolist()
    return t


def stroke_keyframes(library: Library, name: str) -> tuple[list[int], list[int]]:
    """Library indices and frame offsets of the stroke that key frame ``name`` starts: the
    key frames of its body half taken from the same source, in library order."""
    first = library.get(name)
    idx = [i for i, k in enumerate(library.keyframes)
           if k.half == first.half and k.source == first.source and not k.mirrored
           and k.frame >= first.frame]
    return idx, [library.keyframes[i].frame - first.frame for i in idx]


def detect(analysis: Analysis, library: Library, keyframe: str | None = None, *,
           score: str = "own", single: bool = False) -> dict:
    """Detections of the start of the stroke that ``keyframe`` (default: the first) begins.

    With ``single`` the paper's rule: minima of that key frame's own curve; otherwise the
    stroke's key frames together (``detect_strokes``). ``score`` "own" uses the matcher's
    own cost, "residual" the translation residual, "combined" both.
    """
    name = keyframe or library.keyframes[0].name
    library.get(name)  # a clear error for an unknown name
    col = library.names().index(name)
    table = score_table(analysis.results, score)
    idx, offsets = stroke_keyframes(library, name)
    if single or len(idx) < 2:
        frames = find_minima(table[:, col], min_separation=stroke_length(
            [library.keyframes[i].frame for i in idx]))
    else:
        frames, _ = detect_strokes(table[:, idx], offsets)
    curves = {n: [None if not np.isfinite(v) else round(float(v), 4) for v in table[:, i]]
              for i, n in enumerate(library.names())}
    return {"keyframe": name, "score": score,
            "detections": [{"frame": int(f), "keyframe": name,
                            "distance": float(analysis.results.distances[f, col])}
                           for f in frames],
            "curves": curves}


def distance_matrix(video_path, analysis: Analysis, library: Library, frames: range, *,
                    against: str = "self", half: str = "upper",
                    options: PipelineOptions | None = None, score: str = "residual") -> np.ndarray:
    """The paper's distance matrix (figures 4-6) over a frame range.

    ``against="keyframes"``: (F, K) rows of the key frames' curves; ``"self"``: (F, F), every
    frame of the range matched to every other as if it were a key frame (its edges in the
    same region and with the key frames' sampling step). Row = reference, column = frame.
    """
    frames = list(frames)
    if against == "keyframes":
        return score_table(analysis.results, score)[frames]
    if against != "self":
        raise ValueError(f"against must be 'self' or 'keyframes', got {against!r}")
    from .track.pipeline import PreparedLibrary, frame_edges

    prep = PreparedLibrary(library, options or PipelineOptions())
    if half not in prep.steps:
        raise ValueError(f"the library has no {half} key frames to take the sampling step from")
    step = prep.steps[half]
    with open_video(video_path) as video:
        edges = [frame_edges(video[t], analysis.boxes[t], half, step) for t in frames]
    matcher = prep.matcher
    prepared = matcher.prepare_many(edges)
    out = np.full((len(frames), len(frames)), np.inf)
    for j, e in enumerate(edges):
        for i, m in enumerate(matcher.match_many(prepared, e)):
            out[i, j] = m.distance if score == "residual" else m.own_cost
    return out
