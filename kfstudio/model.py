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
