"""Joints carried from their anchors by optical flow: the anchored motion tracks that the
temporal fusion observes beside the matched estimates.

An anchor is a joint a key frame or the user placed. From every anchor the joint is tracked
forwards until its next anchor and backwards until its previous one, by pyramidal LK at the
joint and its ring, checked forwards and back (``flow.round_trip``); a step whose points
do not hold ends the track until the next anchor (lost: a point stuck on the background is
worse than none). This is what anchored Lucas-Kanade does (``baselines``), and the fusion
should never do worse than it, so its tracks are observations in their own right, each with
a spread from what its drift depends on: the frames since its anchor and the path it has
travelled (``track_spread``; the model is fitted by ``benchmarks/fusion_fit.py``).

Only the frames within a track's reach of an anchor are read; forwards they stream, backwards
they are read in blocks of BLOCK frames from the end, so memory stays flat in the video's
length.

The other baseline a user compares with, linear interpolation between key frames, is an
observation too (``interpolated``): between two anchors of a joint at most a track's reach
apart, the straight line, with a spread from how near the frame is to them, how far the
joint went from one to the other and how much its velocity changes at them
(``interpolation_spread``, fitted the same way on the tuning clips' reference joints).
Where a user corrects every few frames of a fast stroke the line is nearer the truth than
the matcher's estimate or a track that lost the blurred arm.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from .flow import WORK_SIDE, held_median, round_trip, scaled_grey

BLOCK = 64  # frames read at a time by the backward pass


@dataclass(frozen=True)
class AnchoredTrack:
    """One direction's tracks (N frames, J joints); NaN position where no anchor reaches.

    Attributes:
        points: (N, J, 2) px.
        gap: (N, J) frames since the track's anchor.
        path: (N, J) length travelled since the anchor, x the region's height.
    """

    points: np.ndarray
    gap: np.ndarray
    path: np.ndarray


def anchored_tracks(frames: Callable[[int, int], Iterable[np.ndarray]], anchors: np.ndarray,
                    positions: np.ndarray, heights: np.ndarray, config,
                    reach: int | None = None) -> tuple[AnchoredTrack, AnchoredTrack]:
    """Forward and backward tracks of every joint from its anchors.

    frames(start, stop): an iterator over the video's frames start..stop-1.
    anchors: (N, J) bool, the joints placed by a key frame or the user.
    positions: (N, J, 2) px, their positions (read only where ``anchors``).
    heights: (N,) the regions' heights (px), which scale the ring and the path.
    config: the fusion's settings (``temporal.FusionConfig``: the ring, the round trip).
    reach: a track ends this many frames from its anchor, and only the frames within
        reach of an anchor are read (None: to the next anchor, the whole video).
    """
    anchors = np.asarray(anchors, bool)
    n, n_j = anchors.shape
    if positions.shape[:2] != (n, n_j) or len(heights) != n:
        raise ValueError(f"anchors (N, J), positions (N, J, 2) and heights (N,) must agree, "
                         f"got {anchors.shape}, {positions.shape}, {np.shape(heights)}")
    out = []
    for forward in (True, False):
        track = AnchoredTrack(np.full((n, n_j, 2), np.nan), np.full((n, n_j), np.inf),
                              np.full((n, n_j), np.inf))
        for start, stop in _windows(np.flatnonzero(anchors.any(axis=1)), n, reach, forward):
            if forward:
                images, order = frames(start, stop), range(start, stop)
            else:
                images, order = _backward(frames, start, stop), range(stop - 1, start - 1, -1)
            _one_way(images, order, anchors, positions, heights, config, reach, track)
        out.append(track)
    return out[0], out[1]


def true_runs(mask) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in the 1-D ``mask``."""
    edges = np.flatnonzero(np.diff(np.r_[False, np.asarray(mask, bool), False].astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _windows(anchored: np.ndarray, n: int, reach: int | None, forward: bool):
    """(start, stop) runs of the frames that a track from the ``anchored`` frames reaches."""
    if reach is None:
        return [(0, n)] if len(anchored) else []
    need = np.zeros(n + 1, bool)
    for a in anchored:
        if forward:
            need[a: min(a + reach + 1, n)] = True
        else:
            need[max(a - reach, 0): a + 1] = True
    return true_runs(need[:n])


def _backward(frames, start: int, stop: int) -> Iterator[np.ndarray]:
    """The frames stop-1 .. start, read BLOCK at a time."""
    for high in range(stop, start, -BLOCK):
        block = list(frames(max(high - BLOCK, start), high))
        yield from reversed(block)


def _one_way(images: Iterable[np.ndarray], order: range, anchors, positions, heights,
             config, reach: int | None, out: AnchoredTrack) -> None:
    """Track the joints along ``order`` (the frames ``images`` gives), into ``out``."""
    n_j = anchors.shape[1]
    p = np.zeros((n_j, 2))
    alive = np.zeros(n_j, bool)
    g, s = np.zeros(n_j), np.zeros(n_j)
    prev, scale, last = None, 1.0, None
    for t, image in zip(order, images, strict=False):
        if prev is None:
            scale = min(1.0, WORK_SIDE / max(image.shape[:2]))
        grey = scaled_grey(image, scale)
        if prev is not None and alive.any():
            d, _, ok = round_trip(prev, grey, p, heights[last], scale, config)
            held = alive & (ok.sum(axis=1) >= 2)
            move = np.zeros((n_j, 2))
            if held.any():
                move[held] = held_median(d[held], ok[held])
            p = p + move
            s = s + np.hypot(*move.T) / max(heights[last], 1.0)
            g = g + 1
            alive = held if reach is None else held & (g <= reach)
        at = anchors[t]
        p[at], g[at], s[at] = positions[t, at], 0, 0
        alive = alive | at
        out.points[t, alive], out.gap[t, alive], out.path[t, alive] = \
            p[alive], g[alive], s[alive]
        prev, last = grey, t


def track_spread(track: AnchoredTrack, coefficients: tuple[float, float, float]) -> np.ndarray:
    """(N, J) the track's spread about the truth, x the region's height (inf where it has
    none): sd^2 = exp(c0 + c1 log(1 + 10 path) + c2 log(1 + gap))."""
    log_var = track_features(track) @ np.asarray(coefficients, np.float64)
    return np.where(np.isfinite(log_var), np.exp(0.5 * log_var), np.inf)


def track_features(track: AnchoredTrack) -> np.ndarray:
    """(N, J, 3) what ``track_spread`` reads (1, log(1 + 10 path), log(1 + gap)); NaN where
    the track has no point (for fitting its coefficients)."""
    seen = np.isfinite(track.gap)
    f = np.stack([np.ones(track.gap.shape), np.log1p(10 * np.where(seen, track.path, 0)),
                  np.log1p(np.where(seen, track.gap, 0))], axis=2)
    return np.where(seen[..., None], f, np.nan)


# -- the straight line between two anchors ----------------------------------------------------
@dataclass(frozen=True)
class Interpolation:
    """Each joint on the straight line between its two nearest anchors (N frames, J joints),
    where they are at most ``reach`` frames apart; NaN elsewhere (before the first anchor,
    after the last, in a wider gap, on the anchors themselves).

    Attributes:
        points: (N, J, 2) px.
        nearness: (N, J) (t - a)(b - t) / (b - a) for a frame t between anchors a and b:
            0 at an anchor, at most a quarter of the gap halfway.
        travel: (N, J) the anchors' distance from each other, x the frame's region height.
        bend: (N, J) how far off the line a joint that keeps the acceleration the anchors
            show would be: 1/2 acc (t - a)(b - t), x the frame's region height, with acc
            the change of velocity from the line before (a' to a) to this one, or from
            this one to the next (b to b'), per frame, whichever is larger (0 for a line
            with no neighbour: a joint's only two anchors).
    """

    points: np.ndarray
    nearness: np.ndarray
    travel: np.ndarray
    bend: np.ndarray


def interpolated(anchors: np.ndarray, positions: np.ndarray, heights: np.ndarray,
                 reach: int) -> Interpolation:
    """Every joint interpolated linearly between consecutive anchors of that joint at most
    ``reach`` frames apart (what a user's key frames give in CVAT; in the correction loop,
    where corrections come a few frames apart, it beats the matcher in a fast stroke).
    ``anchors`` (N, J) bool, ``positions`` (N, J, 2) px (read where ``anchors``),
    ``heights`` (N,) px."""
    anchors = np.asarray(anchors, bool)
    n, n_j = anchors.shape
    if positions.shape[:2] != (n, n_j) or len(heights) != n:
        raise ValueError(f"anchors (N, J), positions (N, J, 2) and heights (N,) must agree, "
                         f"got {anchors.shape}, {positions.shape}, {np.shape(heights)}")
    heights = np.maximum(np.asarray(heights, np.float64), 1.0)
    out = Interpolation(np.full((n, n_j, 2), np.nan), *(np.full((n, n_j), np.nan)
                                                       for _ in range(3)))
    for j in range(n_j):
        at = np.flatnonzero(anchors[:, j]).tolist()
        p = positions[:, j].astype(np.float64)
        for i, (a, b) in enumerate(itertools.pairwise(at)):
            if not 1 < b - a <= reach:
                continue
            t = np.arange(a + 1, b)
            w = ((t - a) / (b - a))[:, None]
            out.points[t, j] = (1 - w) * p[a] + w * p[b]
            out.nearness[t, j] = (t - a) * (b - t) / (b - a)
            out.travel[t, j] = float(np.hypot(*(p[b] - p[a]))) / heights[t]
            v = (p[b] - p[a]) / (b - a)
            acc = 0.0
            if i > 0:  # the line before: a' -> a
                a0 = at[i - 1]
                acc = max(acc, float(np.hypot(*(v - (p[a] - p[a0]) / (a - a0)))) / ((b - a0) / 2))
            if i + 2 < len(at):  # the line after: b -> b'
                b1 = at[i + 2]
                acc = max(acc, float(np.hypot(*((p[b1] - p[b]) / (b1 - b) - v))) / ((b1 - a) / 2))
            out.bend[t, j] = 0.5 * acc * (t - a) * (b - t) / heights[t]
    return out


def interpolation_spread(line: Interpolation, coefficients: tuple[float, ...]) -> np.ndarray:
    """(N, J) the interpolation's spread about the truth, x the region's height (inf where
    it has none): sd^2 = exp(c0 + c1 log(1 + nearness) + c2 log(1 + 10 travel) + c3 log(1 +
    10 bend))."""
    log_var = interpolation_features(line) @ np.asarray(coefficients, np.float64)
    return np.where(np.isfinite(log_var), np.exp(0.5 * log_var), np.inf)


def interpolation_features(line: Interpolation) -> np.ndarray:
    """(N, J, 4) what ``interpolation_spread`` reads (1, log(1 + nearness), log(1 + 10
    travel), log(1 + 10 bend)); NaN where there is no line (for fitting its coefficients)."""
    seen = np.isfinite(line.nearness)
    f = np.stack([np.ones(seen.shape), np.log1p(np.where(seen, line.nearness, 0)),
                  np.log1p(10 * np.where(seen, line.travel, 0)),
                  np.log1p(10 * np.where(seen, line.bend, 0))], axis=2)
    return np.where(seen[..., None], f, np.nan)
