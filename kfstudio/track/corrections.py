"""A user's corrections fused into the track near them, without running the rest again.

A correction (a joint the user put right on a frame that is not a key frame) is an anchor of
the temporal fusion (``track.temporal``), like a key frame's joint: the frames around it
follow it, through the anchored motion tracks for up to ``track_frames`` frames and through
the smoother's motion beyond. Its pull on the full fusion falls off with distance, so only
a window of REACH x ``track_frames`` frames on either side of the corrected frames is fused
again (wider where the joints still move near its edges: ``grown``), from the fusion's own
inputs kept with the track (``FusionInput``), with the stretch's two end frames held where
the run put them (``fuse_window``): the track stays continuous at the seams and is
unchanged outside the windows. A window's result depends on the run and the corrections in
and near it alone, so removing a window's last correction gives the run's joints back
exactly. Against fusing the whole video again with the corrections among the anchors
(``corrected_reference``), the windows' joints agree to a small fraction of the region's
height (tests/test_corrections.py; real clips: ``benchmarks/correction_fusion.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np

from ..model import PROVENANCE, Library, Track
from .limbs import keep_near_parents
from .temporal import FusionConfig, fuse_joints

# The window reaches REACH x ``track_frames`` frames either side of its corrections, and
# grows by as many on a side while its joints move by more than SEAM_TOL x the region's
# height within ``track_frames`` of that side's held edge. Measured on real clips (the
# sample, the golf swings; ``benchmarks/correction_fusion.py``): the whole video fused
# again moved joints by up to 0.25-0.45 x the height within 30 frames of a correction, by
# 0.01-0.03 at 60-70 frames and by nothing beyond 70, except on the slowed-down golf swing
# 3 (0.11 at 90-100 frames, nothing beyond 100).
REACH = 3
SEAM_TOL = 0.01
# a window (with its margins) over more than this share of the video is the whole video:
# fused once, not grown step by step (on the 150-450-frame clips a grown window cost as
# much as the whole)
WHOLE_SHARE = 0.5
KEPT = 64  # windows kept for undo and redo (the oldest go first)

USER = PROVENANCE.index("user")
MATCHED = PROVENANCE.index("matched")
NONE = PROVENANCE.index("none")


@dataclass(frozen=True, eq=False)
class FusionInput:
    """What the temporal fusion of a run was given, kept (in memory) with its track.

    Attributes:
        joints: (N, J, 4) the joints before the fusion (after the chain pass).
        provenance: (N, J) index into PROVENANCE.
        boxes: (N, 4) the frames' regions (their heights scale the spreads).
        config: the fusion's parameters.
        spread: (N, J) the matched joints' spreads, or None (``fuse_joints``).
        library: the run's library (a point's reach from its parent, ``track.limbs``).
        size: (w, h) of the video.
    """

    joints: np.ndarray
    provenance: np.ndarray
    boxes: np.ndarray
    config: FusionConfig
    spread: np.ndarray | None
    library: Library
    size: tuple[int, int]


Corrections = dict[int, dict[int, "list[float] | tuple[float, ...]"]]


def correction_windows(frames: Iterable[int], n: int, config: FusionConfig
                       ) -> list[tuple[int, int]]:
    """The frames [a, b) fused again for corrections on ``frames`` of an ``n``-frame video:
    REACH x ``track_frames`` either side of each, overlapping windows merged, in order."""
    reach = REACH * max(int(config.track_frames), 1)
    out: list[tuple[int, int]] = []
    for f in sorted({int(f) for f in frames}):
        if not 0 <= f < n:
            raise ValueError(f"a correction on frame {f}; the track has frames 0..{n - 1}")
        a, b = max(0, f - reach), min(n, f + reach + 1)
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def fuse_window(frame_range: Callable[[int, int], Iterable[np.ndarray]], fused: np.ndarray,
                given: FusionInput, corrections: Corrections, window: tuple[int, int]
                ) -> np.ndarray:
    """(b - a, J, 4) the joints of frames a..b-1 fused again with the corrections in the
    window as anchors; ``fused`` (N, J, 4) is the run's track.

    The stretch fused reaches ``track_frames`` further on either side (the margin: every
    anchor whose motion track or line to the next anchor reaches into the window is in it,
    so the window sees what the run saw), and the stretch's two end frames are held at the
    run's joints (where it does not end the video): given them, the smoother's frames
    inside depend on nothing outside.
    frame_range: frame_range(start, stop) iterates the video's frames start..stop-1.
    corrections: {frame: {joint: (x, y, visible)}}; a joint marked not visible is no anchor
        (it is returned as the user left it)."""
    a, b = window
    n = len(fused)
    if not 0 <= a < b <= n:
        raise ValueError(f"window {window} is not within the track's {n} frames")
    margin = max(int(given.config.track_frames), 1)
    a0, b0 = max(0, a - margin), min(n, b + margin)
    joints = np.array(given.joints[a0:b0], np.float64)
    prov = np.array(given.provenance[a0:b0])
    held = np.zeros(prov.shape, bool)
    for edge, f, inside in ((0, a0, a0 > 0), (-1, b0 - 1, b0 < n)):
        if inside:
            held[edge] = prov[edge] == MATCHED
            joints[edge, held[edge]] = fused[f, held[edge]]
    put = _put(corrections, a0, b0, joints.shape[1])
    for (i, j), v in put.items():
        joints[i, j, :3], joints[i, j, 3] = v, 1.0
        prov[i, j] = USER if v[2] > 0 else NONE
        held[i, j] = False

    def local(start: int, stop: int):
        return frame_range(a0 + start, a0 + min(stop, b0 - a0))

    spread = given.spread[a0:b0] if given.spread is not None else None
    out, _ = fuse_joints(lambda: local(0, b0 - a0), joints, prov, given.boxes[a0:b0],
                         given.config, spread=spread, frame_range=local, held=held)
    free = (given.provenance[a0:b0] == MATCHED) & (prov != USER) & ~held
    out, _ = keep_near_parents(out, given.library, given.size, free)
    for (i, j), v in put.items():
        out[i, j, :3], out[i, j, 3] = v, 1.0
    return out[a - a0:b - a0]


def _put(corrections: Corrections, a: int, b: int, n_j: int) -> dict:
    """{(frame - a, joint): (x, y, visible)} of the corrections within [a, b)."""
    out = {}
    for f, c in corrections.items():
        if a <= int(f) < b:
            for j, v in c.items():
                if not 0 <= int(j) < n_j:
                    raise ValueError(f"a correction of joint {j} on frame {f}; the skeleton "
                                     f"has {n_j} joints")
                out[(int(f) - a, int(j))] = tuple(float(x) for x in v[:3])
    return out


def corrected_track(track: Track, corrections: Corrections,
                    frame_range: Callable[[int, int], Iterable[np.ndarray]] | None,
                    windows: dict | None = None) -> Track:
    """``track`` with the corrections in it: each one's joints as the user put them
    (provenance "user"), and the frames near them fused again (``fuse_window``) where the
    track keeps its fusion's inputs (``track.fusion_input``) and ``frame_range`` is given;
    elsewhere (an imported track, a first pass) the corrections are only laid over it.
    A window grows (``grown``) while its joints still move near its held edges, so a
    correction that carries far is fused as far as it carries.
    ``windows``: a dict that keeps each window's joints by its frames and corrections, so a
    window an edit did not touch is not fused again (the caller keeps one per track)."""
    joints, prov = np.array(track.joints), np.array(track.provenance)
    for f in corrections:
        if not 0 <= int(f) < track.n_frames:
            raise ValueError(f"a correction on frame {f}; the track has frames "
                             f"0..{track.n_frames - 1}")
    given = track.fusion_input
    if given is not None and given.joints.shape != track.joints.shape:
        given = None  # the track was cut or changed since its run: its inputs do not apply
    if given is not None and frame_range is not None and corrections:
        for (a, b), part in _fused_windows(track.joints, given, corrections, frame_range,
                                           {} if windows is None else windows):
            joints[a:b] = part
    for f, c in corrections.items():
        for j, v in c.items():
            joints[int(f), int(j), :3], joints[int(f), int(j), 3] = v[:3], 1.0
            prov[int(f), int(j)] = USER
    return replace(track, joints=joints.astype(np.float32), provenance=prov)


def _fused_windows(fused, given, corrections, frame_range, kept: dict) -> list:
    """[((a, b), joints)] the windows fused again, each grown until it holds what its
    corrections move, and merged where they meet."""
    pending = correction_windows(corrections, len(fused), given.config)
    done: list = []
    while pending:
        a, b = pending.pop(0)
        margin = max(int(given.config.track_frames), 1)  # fuse_window reads this far out
        if b - a + 2 * margin > WHOLE_SHARE * len(fused):
            a, b = 0, len(fused)
            pending = []
            done = []
        key = (a, b, _key(corrections, a - margin, b + margin))
        if key not in kept:
            part = fuse_window(frame_range, fused, given, corrections, (a, b))
            kept[key] = (part, grown(part, fused, given, (a, b)))
            for old in list(kept)[:-KEPT]:  # dicts keep insertion order: oldest first
                del kept[old]
        part, wider = kept[key]
        if wider == (a, b):
            done.append(((a, b), part))
            continue
        a, b = wider  # fused again as one with every window it now meets
        for w in [w for w, _ in done if w[0] <= b and a <= w[1]]:
            a, b = min(a, w[0]), max(b, w[1])
        done = [(w, p) for w, p in done if not (w[0] <= b and a <= w[1])]
        for w in [w for w in pending if w[0] <= b and a <= w[1]]:
            a, b = min(a, w[0]), max(b, w[1])
        pending = [w for w in pending if not (w[0] <= b and a <= w[1])]
        pending.insert(0, (a, b))
    return done


def grown(part: np.ndarray, fused: np.ndarray, given: FusionInput,
          window: tuple[int, int]) -> tuple[int, int]:
    """The window, wider by REACH x ``track_frames`` on each side where its joints still
    moved by more than SEAM_TOL x the region's height within ``track_frames`` of its held
    edge (the correction's pull reaches past it); the window itself where it holds."""
    a, b = window
    n = len(fused)
    band = max(int(given.config.track_frames), 1)
    step = REACH * band
    heights = np.maximum(given.boxes[a:b, 3] - given.boxes[a:b, 1], 1.0)
    moved = np.hypot(*(part[:, :, :2] - fused[a:b, :, :2]).transpose(2, 0, 1))
    moved = np.nan_to_num(moved / heights[:, None]).max(axis=1)
    if a > 0 and moved[:band].max() > SEAM_TOL:
        a = max(0, a - step)
    if b < n and moved[-band:].max() > SEAM_TOL:
        b = min(n, b + step)
    return a, b


def corrected_reference(track: Track, corrections: Corrections,
                        frame_range: Callable[[int, int], Iterable[np.ndarray]]) -> Track:
    """What ``corrected_track`` stands for, slowly: the whole video fused again from the
    track's fusion inputs with the corrections among the anchors (the reference the tests
    and ``benchmarks/correction_fusion.py`` compare the windows with)."""
    given = track.fusion_input
    if given is None or given.joints.shape != track.joints.shape:
        raise ValueError("the track keeps no fusion inputs of its own length")
    n = track.n_frames
    whole = fuse_window(frame_range, track.joints, given, corrections, (0, n))
    prov = np.array(track.provenance)
    for (f, j) in _put(corrections, 0, n, prov.shape[1]):
        prov[f, j] = USER
    return replace(track, joints=whole.astype(np.float32), provenance=prov)


def _key(corrections: Corrections, a: int, b: int) -> tuple:
    return tuple(sorted((int(f), int(j), tuple(float(x) for x in v[:3]))
                        for f, c in corrections.items() if a <= int(f) < b
                        for j, v in c.items()))
