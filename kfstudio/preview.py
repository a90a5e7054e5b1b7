"""A first pass over the whole video in seconds: every k-th frame analysed and tracked, the
frames between filled in.

The sampled frames (every ``every``-th, by default ``track.config.preview_every``: about
PREVIEW_FRAMES of them, at least every PREVIEW_EVERY-th; the last one, and every frame that
holds one of the video's own key frames or a box the user gave) are written losslessly to a
temporary image folder named like the video (in the system's temporary folder, removed
after), so the whole pipeline (region, head and body, matching, chain prior, fusion) runs on
them as on a short video, its own key frames included, at about 1/``every`` of the cost.
The track is then put back on every frame: joints, regions and distances linearly
interpolated between the sampled frames, the chosen key frame and the region's source taken
from the nearer one, and a frame between two sampled ones counts as matched at
PREVIEW_CONFIDENCE x the interpolated confidence, so the studio shows it as less sure. It
is a preview: the full run refines every frame.

(The issue asked for the frames between to be filled by the temporal fusion. On the full
video that fusion reads every frame twice or more, which alone is several seconds on the
sample; the interpolation is what fits in the first seconds. benchmarks/preview_speed.py
measures what the preview costs and how far it is from the full run.)
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from .analysis import Analysis, analyse, own_keyframes, track
from .io.video import open_video
from .model import PROVENANCE, Library, Track
from .track.config import preview_every
from .track.pipeline import FrameResults
from .track.region import Regions

PREVIEW_CONFIDENCE = 0.5
# the sampled frames are written as BMP (1.5 ms to write and to read a 640x360 frame) up to
# this many bytes, else as PNG (18 ms and 7 ms, a third of the size): every stage reads them
RAW_BUDGET = 2 << 30


def preview_frames(n: int, every: int, keep=()) -> np.ndarray:
    """Sorted frame indices: 0, every, 2 every, ..., the last frame, and ``keep``."""
    if n < 1:
        raise ValueError("a preview needs at least one frame")
    if every < 1:
        raise ValueError(f"the preview's step must be at least 1, got {every}")
    keep = [int(f) for f in keep if 0 <= int(f) < n]
    return np.unique(np.r_[np.arange(0, n, every), n - 1, keep]).astype(np.int64)


def preview_track(video_path, library: Library, every: int | None = None,
                  **kwargs) -> Track:
    """The preview track of every frame (``preview``'s, without its analysis)."""
    return preview(video_path, library, every, **kwargs)[1]


def preview(video_path, library: Library, every: int | None = None, *,
            workers: int = 1, progress: Callable[[str, int, int], None] | None = None,
            user_boxes: dict[int, tuple] | None = None,
            user_regions: dict[int, tuple] | None = None,
            analyse_options: dict | None = None,
            track_options: dict | None = None) -> tuple[Analysis, Track]:
    """The preview's analysis and track, both on every frame of the video, from its sampled
    frames; the analysis's distances, costs and looks interpolated like the track's, so
    that ``detection.detect`` with ``library`` reads them at the video's own frame rate.

    ``user_boxes`` and ``user_regions`` (frame -> box, as ``analysis.analyse`` takes them)
    are sampled too. ``analyse_options`` and ``track_options`` go to ``analysis.analyse``
    and ``analysis.track`` as they are (no results cache: the sampled frames are a video
    of their own). ``every`` (None: ``track.config.preview_every``) is in
    ``track.meta["preview"]["every"]``."""
    own = own_keyframes(library, video_path)
    with open_video(video_path) as video:
        n, fps = len(video), video.fps
        every = preview_every(n) if every is None else every
        frames = preview_frames(n, every, [*own, *(user_boxes or {}), *(user_regions or {})])
        index = {int(f): i for i, f in enumerate(frames)}

        def sampled_boxes(boxes):
            return {index[int(f)]: b for f, b in (boxes or {}).items() if int(f) in index}

        with tempfile.TemporaryDirectory(prefix="kfstudio-preview-") as tmp:
            folder = Path(tmp) / Path(video_path).name
            folder.mkdir()
            w, h = video.size
            raw = len(frames) * w * h * 3 <= RAW_BUDGET
            for i, f in enumerate(frames):
                name = folder / f"{i:07d}.{'bmp' if raw else 'png'}"
                if not cv2.imwrite(str(name), video[int(f)],
                                   [] if raw else [cv2.IMWRITE_PNG_COMPRESSION, 1]):
                    raise OSError(f"{name}: the first pass cannot write its frames there "
                                  "(is the temporary folder full?)")
                if progress and (i % 10 == 9 or i == len(frames) - 1):
                    progress("preview", i + 1, len(frames))
            mine = {id(k) for ks in own.values() for k in ks}
            sampled = replace(library, keyframes=tuple(
                replace(k, source=str(folder), frame=index[k.frame]) if id(k) in mine else k
                for k in library.keyframes))
            options = dict(analyse_options or {})
            if options.get("region_keyframes") is not None:  # frames of the video: renumbered
                options["region_keyframes"] = {index[int(f)] for f in
                                               options["region_keyframes"] if int(f) in index}
            a = analyse(folder, sampled, workers=workers, progress=progress,
                        user_boxes=sampled_boxes(user_boxes),
                        user_regions=sampled_boxes(user_regions), **options)
            short = track(a, sampled, workers=workers, progress=progress,
                          **(track_options or {}))
    done = filled(short, frames, n, fps, str(video_path))
    done.meta["preview"]["every"] = int(every)
    return filled_analysis(a, frames, n, fps, str(video_path)), done


def filled_analysis(short: Analysis, frames: np.ndarray, n: int, fps: float,
                    video: str) -> Analysis:
    """``short`` (an analysis of the frames ``frames`` of a video of ``n``) on every frame:
    distances, own costs, looks and regions interpolated, the rest from the nearer sampled
    frame (no head/body quadrangles, no cache)."""
    frames = np.asarray(frames, np.int64)
    t = np.arange(n)
    near = _nearest(frames, t)
    r = short.results
    results = FrameResults(_curves(r.distances, frames, t, near),
                           _curves(r.own_costs, frames, t, near), r.joints[near],
                           r.n_edges[near])
    boxes = _lines(short.boxes, frames, t)
    searched = short.regions.searched  # the sampled frames the finder searched
    regions = Regions(boxes, short.regions.source[near],
                      np.interp(t, frames, short.regions.confidence),
                      searched=None if searched is None else np.isin(t, frames[searched]))
    look = None if short.appearance is None else _curves(short.appearance, frames, t, near)
    fit_look = (None if short.fit_appearance is None else
                _curves(short.fit_appearance, frames, t, near))
    return Analysis(video, float(fps), short.size, boxes, None, results, short.recomputed,
                    regions, None, short.retransferred, look, short.matcher, fit_look)


def _lines(values: np.ndarray, frames: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, C) each column of ``values`` (len(frames), C) linearly interpolated at ``t``."""
    return np.column_stack([np.interp(t, frames, values[:, c]) for c in range(values.shape[1])])


def _curves(values: np.ndarray, frames: np.ndarray, t: np.ndarray,
            near: np.ndarray) -> np.ndarray:
    """(N, K) each column interpolated between its finite sampled values; inf where the
    nearer sampled frame has none."""
    values = np.asarray(values, np.float64)
    out = np.full((len(t), values.shape[1]), np.inf)
    for k in range(values.shape[1]):
        ok = np.isfinite(values[:, k])
        if ok.any():
            out[:, k] = np.interp(t, frames[ok], values[ok, k])
        out[~ok[near], k] = np.inf
    return out


def filled(short: Track, frames: np.ndarray, n: int, fps: float, video: str) -> Track:
    """``short`` (a track of the frames ``frames`` of a video of ``n``) on every frame."""
    frames = np.asarray(frames, np.int64)
    if len(frames) != short.n_frames:
        raise ValueError(f"{short.n_frames} tracked frames for {len(frames)} sampled ones")
    t = np.arange(n)
    near = _nearest(frames, t)
    between = ~np.isin(t, frames)
    joints = short.joints[near].astype(np.float64)
    for j in range(joints.shape[1]):
        seen = short.joints[:, j, 2] > 0  # between seen positions only (unseen ones are 0)
        if seen.any():
            for c in (0, 1, 3):
                value = np.interp(t, frames[seen], short.joints[seen, j, c])
                joints[:, j, c] = np.where(joints[:, j, 2] > 0, value, joints[:, j, c])
    joints[between, :, 3] *= PREVIEW_CONFIDENCE
    prov = short.provenance[near].copy()
    seen = prov[between] != PROVENANCE.index("none")
    prov[between] = np.where(seen, PROVENANCE.index("matched"), PROVENANCE.index("none"))
    dist = _curves(short.distances, frames, t, near).astype(np.float32)
    meta = dict(short.meta)
    if "boxes" in meta:
        b = np.asarray(meta["boxes"], np.float64)
        meta["boxes"] = np.round(_lines(b, frames, t), 2).tolist()
    for key in ("region_source", "region_confidence"):
        if key in meta:
            meta[key] = [meta[key][i] for i in near]
    if "fit" in meta and "per_frame" in meta["fit"]:
        meta["fit"] = {**meta["fit"], "per_frame": [meta["fit"]["per_frame"][i] for i in near]}
    if "empty_frames" in meta:
        meta["empty_frames"] = [int(frames[i]) for i in meta["empty_frames"]]
    meta.pop("quads", None)  # the head/body quadrangles are not interpolated
    meta["preview"] = {"sampled": frames.tolist()}  # the frames tracked; the rest filled
    return replace(short, fps=float(fps), video=video, chosen=short.chosen[near].copy(),
                   distances=dist, joints=joints.astype(np.float32), provenance=prov,
                   meta=meta)


def _nearest(frames: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index into ``frames`` (sorted) of the nearest sampled frame of each of ``t``."""
    right = np.clip(np.searchsorted(frames, t), 0, len(frames) - 1)
    left = np.clip(right - 1, 0, len(frames) - 1)
    return np.where(np.abs(frames[left] - t) <= np.abs(frames[right] - t), left, right)
