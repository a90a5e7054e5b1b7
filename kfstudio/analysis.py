"""Running the pipeline on a video file with caching: used by the CLI and the studio."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .io.cache import ResultCache, digest, keyframe_digest
from .io.video import open_video
from .model import Keyframe, Library, Track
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
    results: FrameResults
    recomputed: tuple[str, ...]  # key frames whose matches were computed (not cached)


def own_keyframes(library: Library, video_path) -> dict[int, Keyframe]:
    """Key frames taken from this video, by frame index (their boxes and joints are known)."""
    name = Path(video_path).name
    return {k.frame: k for k in library.keyframes
            if k.source and Path(k.source).name == name and not k.mirrored}


def analyse(video_path, library: Library, options: PipelineOptions | None = None, *,
            workers: int = 1, cache_dir=None,
            progress: Callable[[str, int, int], None] | None = None) -> Analysis:
    """Localise, then match every frame to every key frame (cached per key frame)."""
    options = options or PipelineOptions()
    with open_video(video_path) as video:
        n, fps, size = len(video), video.fps, video.size
        cache = ResultCache(cache_dir, video_path) if cache_dir else None
        known = {f: k.box for f, k in own_keyframes(library, video_path).items()}
        loc_key = digest("loc", *[keyframe_digest(k, "") for k in library.keyframes],
                         sorted(known.items()))
        boxes = cache.load_boxes(loc_key) if cache else None
        if boxes is None:
            templates = templates_from_keyframes(library.keyframes, library.skeleton)
            boxes, _ = localise(iter(video), templates, known)
            if cache:
                cache.save_boxes(loc_key, boxes)
    k_all, n_j = len(library.keyframes), len(library.skeleton.joints)
    dist = np.full((n, k_all), np.inf)
    own = np.full((n, k_all), np.inf)
    joints = np.zeros((n, k_all, n_j, 4))
    n_edges = np.zeros((n, 2), np.int64)
    keys = [keyframe_digest(k, options) for k in library.keyframes]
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

        res = match_frames(video_path, sub, boxes, options, workers=workers, progress=tick)
        for col, i in enumerate(todo):
            dist[:, i], own[:, i], joints[:, i] = (res.distances[:, col], res.own_costs[:, col],
                                                   res.joints[:, col])
            if cache:
                cache.save_keyframe(keys[i], res.distances[:, col], res.own_costs[:, col],
                                    res.joints[:, col], res.n_edges)
        n_edges = res.n_edges
    return Analysis(str(video_path), fps, size, boxes, FrameResults(dist, own, joints, n_edges),
                    tuple(library.keyframes[i].name for i in todo))


def track(analysis: Analysis, library: Library, markov: bool = False,
          score: str = "residual") -> Track:
    t = build_track(analysis.results, library, fps=analysis.fps, video=analysis.video,
                    markov=markov, keyframe_frames=own_keyframes(library, analysis.video),
                    score=score)
    t.meta.update({"width": analysis.size[0], "height": analysis.size[1],
                   "boxes": np.round(analysis.boxes, 2).tolist()})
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
