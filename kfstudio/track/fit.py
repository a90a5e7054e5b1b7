"""Does a library fit a video? A measure from the matcher's own evidence and, across
people, from how the frames' regions look (``look_fit``, ``track.appearance``).

A frame fits a key frame when enough of their matched pairs agree: the matcher's own cost
is 1 - (cosine-weighted agreeing pairs) / pairs (``shape.match``), so the agreeing pairs
are (1 - own cost) x the pairs of the one-to-one assignment, which pairs every point of the
smaller side (the key frame's edge points or the frame region's). A frame fits where its
best key frame of a half has at least FIT_PAIRS agreeing pairs; a video fits where at least
FITS_SHARE of its frames do.

Counting pairs, not their share, is the point: a region that sits on a small part of the
person (a few dozen edge points) can agree in share as well as a right one and still place
nothing right. Measured on the three real golf swings (``benchmarks/cross_person.py``,
library from one golfer's 4 phase key frames, upper body; docs/cross-person.md): with a
video's own key frames 63 / 79 / 100 % of frames fit (PCK@0.2 0.97 / 0.94 / 0.91); with
another golfer's library 0-2 % on all six pairs (PCK@0.2 0.09-0.81). The measure says
where the matcher's evidence is; it cannot tell a foreign library that happens to track
fairly (0.81, carried by the temporal fusion with motion) from one that does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import Library

LOOK_FIT = 0.32  # appearance distance (track.appearance) at or below which a frame fits ...
LOOK_ZERO = 0.40  # ... and above which its look says nothing (linear in between)
FIT_PAIRS = 8.0  # agreeing pairs of a frame's best key frame for the frame to fit
FITS_SHARE = 0.25  # a video fits where at least this share of its frames fit ...
NO_FIT_SHARE = 0.10  # ... and does not fit below this; in between it fits in part
# by look alone a video fits where this share of its frames look like a key frame; from
# FITS_SHARE to it, in part (set on the golf pairs and held-out swings, library_fit)
FITS_LOOK_SHARE = 0.6
# a video without own key frames whose person the finder found on fewer than this share of
# the frames it searched has a region followed by motion from a few detections: the look
# of such a region is not evidence that the skeleton is on the person (library_fit)
FOUND_SHARE = 0.25
VERDICTS = ("fits", "fits in part", "does not fit")
_COLUMN = {"upper": (0,), "lower": (1,), "whole": (0, 1)}


@dataclass(frozen=True, eq=False)
class Fit:
    """How a library fits one video.

    Attributes:
        per_frame: (N,) in [0, 1]: agreeing pairs of the frame's best key frame / FIT_PAIRS,
            capped at 1, the best over the halves, or its look (``look_fit``) where that is
            higher (1: the frame fits).
        per_half: half -> (N,) agreeing pairs of its best key frame (0 where nothing matched).
        share: share of frames that fit.
        verdict: one of VERDICTS.
        agreeing: share of frames that fit by agreeing pairs alone (``share`` counts the
            look too); a video fits by these on FITS_SHARE of its frames, by look alone on
            FITS_LOOK_SHARE.
        found: share of the searched frames on which the person finder found the person
            (``Regions.found_share``; None: not known or not searched); below FOUND_SHARE
            the look is not counted.
    """

    per_frame: np.ndarray
    per_half: dict
    share: float
    verdict: str
    agreeing: float = 0.0
    found: float | None = None

    @property
    def look_ignored(self) -> bool:
        """Whether the look was left out because the finder rarely found the person."""
        return rarely_found(self.found)

    @property
    def fits(self) -> bool:
        return self.verdict != "does not fit"

    def message(self) -> str:
        """One line for the user: the share, and what to do when it does not fit."""
        pct = f"{100 * self.share:.0f}%"
        if self.verdict == "fits" and self.agreeing < FITS_SHARE:
            return (f"the library fits this video by look ({pct} of frames look like its key "
                    f"frames, {100 * self.agreeing:.0f}% agree with them): the skeleton is the "
                    "key frames it looks most like, placed on the person; check a few frames")
        if self.verdict == "fits":
            return (f"the library fits this video ({pct} of frames agree with its key frames "
                    "or look like them)")
        if self.verdict == "fits in part" and self.share >= FITS_SHARE:
            return (f"the library fits this video by look only ({pct} of frames look like its "
                    f"key frames, {100 * self.agreeing:.0f}% agree with them): the skeleton is "
                    "the key frames it looks most like, placed on the person; check it, or "
                    "mark a key frame on this video")
        if self.verdict == "fits in part":
            return (f"the library fits this video in part ({pct} of frames): check the track "
                    "where the timeline's fit is low, or mark a key frame there")
        if self.look_ignored:
            return (f"this library does not fit this video (it fits {pct} of frames) and the "
                    f"person was found on only {100 * self.found:.0f}% of the frames "
                    "searched: where the skeleton sits is a guess; mark one or two key frames "
                    "on this video")
        return (f"this library does not fit this video (it fits {pct} of frames): the "
                "skeleton is a guess; mark one or two key frames on this video")


def rarely_found(found: float | None) -> bool:
    """Whether the person finder found the person on fewer than FOUND_SHARE of the frames it
    searched (``Regions.found_share``; None: not asked)."""
    return found is not None and found < FOUND_SHARE


def keyframe_pairs(own_costs: np.ndarray, n_edges: np.ndarray, library: Library,
                   index: int) -> np.ndarray:
    """(N,) agreeing pairs of key frame ``index`` of the library in each frame."""
    k = library.keyframes[index]
    frame_side = np.asarray(n_edges, np.float64)[:, list(_COLUMN[k.half])].sum(axis=1)
    agree = np.clip(1.0 - np.asarray(own_costs, np.float64)[:, index], 0.0, 1.0)
    return np.where(np.isfinite(agree), agree, 0.0) * np.minimum(frame_side, len(k.edges))


def confidence_factor(per_frame: np.ndarray) -> np.ndarray:
    """(N,) factor on a matched joint's confidence: 1 where the frame fits, down to 0.5 where
    no key frame agrees (the fusion with motion may still have placed it well)."""
    return 0.5 + 0.5 * np.clip(np.asarray(per_frame, np.float64), 0.0, 1.0)


def agreeing_pairs(own_costs: np.ndarray, n_edges: np.ndarray, library: Library
                   ) -> dict[str, np.ndarray]:
    """Per half, (N,) agreeing pairs of its best key frame in each frame.

    own_costs: (N, K) the matcher's own cost per frame and key frame (inf or NaN: no match);
    n_edges: (N, 2) edge points of the frame's upper and lower region."""
    own = np.asarray(own_costs, np.float64)
    edges = np.asarray(n_edges, np.float64)
    out = {}
    for half, cols in _COLUMN.items():
        idx = [i for i, k in enumerate(library.keyframes) if k.half == half]
        if not idx:
            continue
        frame_side = edges[:, list(cols)].sum(axis=1)
        pairs = np.minimum(frame_side[:, None],
                           np.array([len(library.keyframes[i].edges) for i in idx])[None, :])
        agree = np.clip(1.0 - own[:, idx], 0.0, 1.0)
        agree = np.where(np.isfinite(agree), agree, 0.0)
        out[half] = (agree * pairs).max(axis=1)
    return out


def look_fit(appearance: np.ndarray) -> np.ndarray:
    """(N,) in [0, 1] from the appearance distances (N, K): 1 where the frame's region looks
    like a key frame (distance <= LOOK_FIT), 0 beyond LOOK_ZERO."""
    a = np.asarray(appearance, np.float64)
    best = np.min(np.where(np.isfinite(a), a, np.inf), axis=1) if a.shape[1] else \
        np.full(len(a), np.inf)
    return np.clip((LOOK_ZERO - best) / (LOOK_ZERO - LOOK_FIT), 0.0, 1.0)


def library_fit(own_costs: np.ndarray, n_edges: np.ndarray, library: Library,
                appearance: np.ndarray | None = None, found: float | None = None) -> Fit:
    """The fit of ``library`` to a video from its frame results (see ``agreeing_pairs``)
    and, given, the appearance distances (N, K) of its regions to the key frames: a frame
    fits when its key frames agree with it or when its region looks like one (``look_fit``).

    ``found``: the share of the frames the person finder searched on which it found the
    person (``Regions.found_share``). Below FOUND_SHARE the look is not counted: such a
    region is the motion of a few detections carried over the video, and a region on the
    wrong part of the person (or beside it) can look like a key frame as well as a right one.
    Measured (asked only where nothing anchors the region: there the finder searches every
    5th frame and is the region's only observation): the real golf swings tracked with
    another golfer's library were found on 68-100 % of the searched frames (PCK@0.2
    0.89-0.99), the
    unlabelled held-out swing on 45 % (0.86-0.92), Pose2Sim's cameras 2 / 3 / 4 with camera
    1's library 75 / 35 / 5 % (0.90 / 0.36 / 0.00), the rendered Penn players and golfers
    64-100 %; swing6, held out, 8 %, its skeleton half a person above the golfer (0.45-0.52),
    where the look alone called the fit "in part". FOUND_SHARE was set after seeing swing6,
    which is then no longer held out for it (docs/cross-person.md).

    The look is what carries across people: on the three real golf swings the smallest
    distance is 0.04-0.11 (median) with a golfer's own key frames, 0.22-0.32 with another
    golfer's (tracked at PCK@0.2 0.80-0.97 by the placed key frames, ``pipeline``), and
    0.36-0.39 with the shipped tennis library on a golfer and a golfer's library on the
    tennis sample (another action: nothing carries); Pose2Sim's camera 1 key frames on
    cameras 2 / 3 / 4 0.32 / 0.33 / 0.36 (PCK@0.2 0.78 / 0.28 / 0.00). LOOK_FIT was set on
    these clips: 0.33 called camera 3 a fit, 0.31 golfer 2's library on golfer 1 (0.86)
    only a fit in part; at 0.32 camera 3 looks like a key frame on 21 % of its frames, too
    few for a fit in part (FITS_SHARE). ``appearance`` must be the look at the regions as
    found (``Analysis.fit_look``), not at regions fitted to the key frames' look."""
    per_half = agreeing_pairs(own_costs, n_edges, library)
    if not per_half:
        raise ValueError("the library has no key frames")
    best = np.max(np.stack(list(per_half.values())), axis=0)
    per_frame = np.minimum(best / FIT_PAIRS, 1.0)
    agreeing = float(np.mean(per_frame >= 1.0)) if len(per_frame) else 0.0
    if appearance is not None and not rarely_found(found):
        per_frame = np.maximum(per_frame, look_fit(appearance))
    share = float(np.mean(per_frame >= 1.0)) if len(per_frame) else 0.0
    # by look alone a fit needs FITS_LOOK_SHARE of the frames: the foreign golf pairs
    # (PCK@0.2 0.72-0.96, with the regions fitted to the look, track.region_fit) look like
    # the key frames on 64-100 % of their frames; golfer 3's library on swing6 (held out, no
    # reference joints) on 48 %, with the skeleton on the sky above the golfer (by eye), so a
    # fit by look was capped at "in part" until the region's fit put golfer 2's library on
    # the other held-out swing at the golfer's size (it had been on his hips). "In part" by
    # look needs as many frames as a fit by agreement (FITS_SHARE): Pose2Sim's camera 3 seen
    # with camera 1's key frames looks like them on 21 % of its frames and is tracked at
    # PCK@0.2 0.23 (by agreeing pairs NO_FIT_SHARE still holds)
    fits = agreeing >= FITS_SHARE or share >= FITS_LOOK_SHARE
    in_part = agreeing >= NO_FIT_SHARE or share >= FITS_SHARE
    verdict = VERDICTS[0 if fits else 1 if in_part else 2]
    return Fit(per_frame, per_half, share, verdict, agreeing, found)
