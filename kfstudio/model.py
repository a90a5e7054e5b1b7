"""The nouns of kfstudio: small frozen dataclasses of numpy arrays.

No loading, saving or drawing lives here; see ``kfstudio.io`` and ``kfstudio.studio``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _as_float_array(name: str, value, shape_tail: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        want = "(n" + "".join(f", {s}" for s in shape_tail) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero((~np.isfinite(arr)).reshape(len(arr), -1).any(axis=1))[0])
        raise ValueError(f"{name} must be finite; entry {bad} is {arr[bad].tolist()}")
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class EdgeSet:
    """Edge points of one shape with their undirected tangent angles.

    Attributes:
        points: (n, 2) float64, pixel coordinates (x right, y down).
        angles: (n,) float64, undirected tangent angle in radians (only its value mod pi matters).
        part: (n,) int64 or None, optional label per point (e.g. body part, contour id).
    """

    points: np.ndarray
    angles: np.ndarray
    part: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.size == 0:
            pts = pts.reshape(0, 2)
        object.__setattr__(self, "points", _as_float_array("points", pts, (2,)))
        ang = np.asarray(self.angles, dtype=np.float64).reshape(-1)
        object.__setattr__(self, "angles", _as_float_array("angles", ang, ()))
        if len(self.angles) != len(self.points):
            raise ValueError(
                f"points and angles must have the same length, got {len(self.points)} "
                f"points and {len(self.angles)} angles"
            )
        if self.part is not None:
            part = np.asarray(self.part)
            if part.shape != (len(self.points),) or not np.issubdtype(part.dtype, np.integer):
                raise ValueError(
                    f"part must be ({len(self.points)},) integers, got {part.shape} {part.dtype}"
                )
            part = np.ascontiguousarray(part, dtype=np.int64)
            part.setflags(write=False)
            object.__setattr__(self, "part", part)

    def __len__(self) -> int:
        return len(self.points)

    @staticmethod
    def empty() -> EdgeSet:
        """An edge set with no points (e.g. an empty image region)."""
        return EdgeSet(np.zeros((0, 2)), np.zeros(0))

    def subset(self, index) -> EdgeSet:
        """The edge set of the points selected by ``index`` (mask or integer indices)."""
        part = None if self.part is None else self.part[index]
        return EdgeSet(self.points[index], self.angles[index], part)

    def translated(self, offset) -> EdgeSet:
        """The same edge set moved by ``offset`` (2,) px."""
        return EdgeSet(self.points + np.asarray(offset, dtype=np.float64), self.angles, self.part)

    def mirrored(self, axis_x: float) -> EdgeSet:
        """The mirror image about the vertical line x = ``axis_x``."""
        pts = self.points.copy()
        pts[:, 0] = 2.0 * axis_x - pts[:, 0]
        return EdgeSet(pts, np.mod(np.pi - self.angles, np.pi), self.part)


@dataclass(frozen=True)
class Skeleton:
    """Joint names, drawing edges, the kinematic tree and the upper/lower body groups.

    Attributes:
        joints: joint names, in the order used by every array of joints.
        edges: (i, j) index pairs of the lines drawn between joints.
        parents: parent joint index per joint for the chain prior (-1 for a root).
        upper: indices of the upper-body joints; lower: of the lower-body joints.
        mirror: index of each joint's left/right counterpart (itself when central).
    """

    joints: tuple[str, ...]
    edges: tuple[tuple[int, int], ...]
    parents: tuple[int, ...]
    upper: tuple[int, ...]
    lower: tuple[int, ...]
    mirror: tuple[int, ...]

    def __post_init__(self) -> None:
        n = len(self.joints)
        if len(set(self.joints)) != n:
            raise ValueError(f"joint names must be unique, got {list(self.joints)}")
        for name, idx in (("edges", [i for e in self.edges for i in e]),
                          ("upper", self.upper), ("lower", self.lower)):
            bad = [i for i in idx if not 0 <= i < n]
            if bad:
                raise ValueError(f"{name} refer to joints {bad} outside 0..{n - 1}")
        if len(self.parents) != n or len(self.mirror) != n:
            raise ValueError(f"parents and mirror need one entry per joint ({n})")

    def index(self, name: str) -> int:
        try:
            return self.joints.index(name)
        except ValueError:
            raise ValueError(f"unknown joint {name!r}; joints are {list(self.joints)}") from None

    @staticmethod
    def person() -> Skeleton:
        """The 14-joint person used throughout kfstudio (Penn Action's 13 joints + neck)."""
        joints = ("head", "neck", "r_shoulder", "l_shoulder", "r_elbow", "l_elbow",
                  "r_wrist", "l_wrist", "r_hip", "l_hip", "r_knee", "l_knee",
                  "r_ankle", "l_ankle")
        edges = ((0, 1), (1, 2), (1, 3), (2, 4), (4, 6), (3, 5), (5, 7), (2, 8), (3, 9),
                 (8, 9), (8, 10), (10, 12), (9, 11), (11, 13))
        # chains: neck -> head, neck -> shoulder -> elbow -> wrist; hips -> knee -> ankle.
        # The two hips are roots of the lower body (the paper matches halves apart).
        parents = (1, -1, 1, 1, 2, 3, 4, 5, -1, 8, 8, 9, 10, 11)
        mirror = (0, 1, 3, 2, 5, 4, 7, 6, 9, 8, 11, 10, 13, 12)
        return Skeleton(joints, edges, parents, tuple(range(8)), tuple(range(8, 14)), mirror)


BODY_HALVES = ("upper", "lower", "whole")


@dataclass(frozen=True, eq=False)
class Keyframe:
    """One hand-made key frame.

    Attributes:
        name: unique within its library, e.g. "forehand_start".
        half: "upper", "lower" or "whole": which part of the body it is matched for.
        source: the video it was taken from (a name or path, for provenance).
        frame: frame index in that video.
        box: (x0, y0, x1, y1) px, the person's region of interest in the frame.
        edges: the key frame's edge points (frame coordinates).
        joints: (J, 3) float64, x, y, visible (0 or 1) per skeleton joint.
        support: per joint, indices into ``edges`` whose correspondences move the joint.
        crop: (h, w, 3) uint8 BGR image of the box, or None.
        silhouettes: traced polylines, each (m, 2) float64 px.
        patches: (J, L, L, 3) uint8 colour patches at the joints, or None.
        mirrored: whether this is the mirror image of another key frame.
        step: edge sampling step (px along an edge chain) of the key frame; frames matched
            to it are sampled with the same step.
    """

    name: str
    half: str
    source: str
    frame: int
    box: tuple[float, float, float, float]
    edges: EdgeSet
    joints: np.ndarray
    support: tuple[np.ndarray, ...]
    crop: np.ndarray | None = None
    silhouettes: tuple[np.ndarray, ...] = ()
    patches: np.ndarray | None = None
    mirrored: bool = False
    step: int = 4

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise ValueError("a key frame needs a non-empty name")
        if self.half not in BODY_HALVES:
            raise ValueError(f"key frame {self.name!r}: half must be one of {BODY_HALVES}, "
                             f"got {self.half!r}")
        joints = np.asarray(self.joints, dtype=np.float64)
        if joints.ndim != 2 or joints.shape[1] != 3:
            raise ValueError(f"key frame {self.name!r}: joints must be (J, 3), got {joints.shape}")
        object.__setattr__(self, "joints", joints)
        if len(self.support) != len(joints):
            raise ValueError(f"key frame {self.name!r}: {len(self.support)} support lists for "
                             f"{len(joints)} joints")
        for j, s in enumerate(self.support):
            if len(s) and (np.min(s) < 0 or np.max(s) >= len(self.edges)):
                raise ValueError(f"key frame {self.name!r}: support of joint {j} refers to "
                                 f"edge points outside 0..{len(self.edges) - 1}")
        x0, y0, x1, y1 = self.box
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"key frame {self.name!r}: box {self.box} is empty")


@dataclass(frozen=True, eq=False)
class Library:
    """Key frames of one action with their skeleton."""

    skeleton: Skeleton
    keyframes: tuple[Keyframe, ...]
    # what each body half's key frames match with, fixed once for the library (see
    # ``track.pipeline.half_settings``): {"upper": {"step": int, "height": float}, ...};
    # None (or a half missing): derived from the half's key frames
    settings: dict | None = None

    def __post_init__(self) -> None:
        names = [k.name for k in self.keyframes]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"key frame names must be unique; repeated: {dupes}")
        for k in self.keyframes:
            if len(k.joints) != len(self.skeleton.joints):
                raise ValueError(f"key frame {k.name!r} has {len(k.joints)} joints, the "
                                 f"skeleton {len(self.skeleton.joints)}")

    def names(self, half: str | None = None) -> list[str]:
        return [k.name for k in self.keyframes if half is None or k.half == half]

    def get(self, name: str) -> Keyframe:
        for k in self.keyframes:
            if k.name == name:
                return k
        raise KeyError(f"no key frame named {name!r}; the library has {self.names()}")


PROVENANCE = ("none", "keyframe", "matched", "user", "imported")


@dataclass(frozen=True, eq=False)
class Track:
    """Per-frame results of tracking one video.

    Attributes:
        keyframe_names: names of the library's key frames, indexing ``distances``.
        halves: the body halves tracked, e.g. ("upper", "lower").
        chosen: (N, H) int32 index of the key frame chosen per frame and half (-1: none).
        distances: (N, K) float32 matching distance of every key frame (inf: no match).
        joints: (N, J, 4) float32: x, y, visible, confidence.
        provenance: (N, J) uint8 index into PROVENANCE.
        fusion_input: what the temporal fusion was given (``track.corrections.FusionInput``),
            kept in memory so that a correction fuses only the frames near it again; never
            saved, and None for a track read from a file or not fused.
        placed_spread: (N, J) float32 or None: where the joints are several other videos'
            key frames blended (``transfer.placed_blend_spread``), how far those lie from
            their mean, x the region's height (NaN elsewhere); in memory only, like
            ``fusion_input`` (the fusion widens those joints' spreads by it).
    """

    skeleton: Skeleton
    fps: float
    video: str
    keyframe_names: tuple[str, ...]
    halves: tuple[str, ...]
    chosen: np.ndarray
    distances: np.ndarray
    joints: np.ndarray
    provenance: np.ndarray
    meta: dict = field(default_factory=dict)
    fusion_input: object | None = field(default=None, repr=False)
    placed_spread: np.ndarray | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return len(self.joints)
