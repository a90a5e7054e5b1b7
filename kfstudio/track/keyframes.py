"""Making key frames: edges of the person, joint support points, crops and colour patches."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..model import EdgeSet, Keyframe, Library, Skeleton
from ..shape.edges import edge_chains, edges_from_chains, step_for

SUPPORT_RADIUS = 0.12  # x the box height: edge points this near a joint move it
MIN_SUPPORT = 6  # ... and at least this many nearest points
PATCH = 9  # L: colour patch side, px
EDGE_TARGET = 150  # edge points per half body region (DESIGN section 1: 100-200)


def half_joints(skeleton: Skeleton, half: str) -> tuple[int, ...]:
    if half == "upper":
        return skeleton.upper
    if half == "lower":
        return skeleton.lower
    return tuple(range(len(skeleton.joints)))


def pad_box(box, pad: float, size: tuple[int, int] | None = None):
    x0, y0, x1, y1 = box
    out = [x0 - pad, y0 - pad, x1 + pad, y1 + pad]
    if size is not None:
        out = [max(out[0], 0), max(out[1], 0), min(out[2], size[0]), min(out[3], size[1])]
    return tuple(float(v) for v in out)


# Region of interest relative to the torso (neck to mid-hip, length s): the box must cover
# the same body parts in every frame, so it is anchored on the torso rather than on the
# silhouette's extent (a raised racket would move the halves' split otherwise).
# x s: beside the torso, above the neck, below the hips
BOX_SIDE, BOX_TOP, BOX_BOTTOM = 1.3, 1.3, 1.75


TORSO = ("neck", "r_hip", "l_hip", "r_shoulder", "l_shoulder")
JOINTS_PAD = 0.15  # a skeleton without a torso: its visible joints' box, padded by this share


def body_box(joints: np.ndarray, skeleton: Skeleton) -> tuple[float, float, float, float]:
    """The region of interest of a person from their joints (J, 3); for a skeleton without
    neck, shoulders and hips (your own: an animal, an object) the box of its visible joints
    padded by JOINTS_PAD of its larger side."""
    idx = {n: skeleton.index(n) for n in TORSO if n in skeleton.joints}
    if len(idx) < 5:
        seen = joints[joints[:, 2] > 0, :2]
        if len(seen) < 2:
            raise ValueError("the region of interest needs at least two visible joints")
        lo, hi = seen.min(axis=0), seen.max(axis=0)
        pad = max(JOINTS_PAD * float((hi - lo).max()), 8.0)
        return (lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad)
    neck = joints[idx["neck"], :2]
    hip = 0.5 * (joints[idx["r_hip"], :2] + joints[idx["l_hip"], :2])
    s = max(float(np.hypot(*(hip - neck))), 1.0)
    cx = 0.5 * (neck[0] + hip[0])
    return (cx - BOX_SIDE * s, neck[1] - BOX_TOP * s, cx + BOX_SIDE * s, hip[1] + BOX_BOTTOM * s)


def support_points(edges: EdgeSet, joints: np.ndarray, joint_ids, radius: float,
                   minimum: int = MIN_SUPPORT) -> tuple[np.ndarray, ...]:
    """Per joint: indices of edge points within ``radius`` (at least ``minimum`` nearest);
    empty for joints outside ``joint_ids`` or not visible."""
    out = []
    for j, (x, y, v) in enumerate(joints):
        if j not in joint_ids or v <= 0 or len(edges) == 0:
            out.append(np.zeros(0, np.int64))
            continue
        d = np.hypot(edges.points[:, 0] - x, edges.points[:, 1] - y)
        near = np.flatnonzero(d <= radius)
        if len(near) < minimum:
            near = np.argsort(d)[:minimum]
        out.append(np.sort(near).astype(np.int64))
    return tuple(out)


def colour_patches(image: np.ndarray, joints: np.ndarray, size: int = PATCH) -> np.ndarray:
    """(J, L, L, 3) uint8 patches centred at the joints (edge-replicated at the border)."""
    half = size // 2
    padded = cv2.copyMakeBorder(image, half, half, half, half, cv2.BORDER_REPLICATE)
    h, w = image.shape[:2]
    out = np.zeros((len(joints), size, size, 3), np.uint8)
    for j, (x, y, _) in enumerate(joints):
        xi, yi = int(np.clip(round(x), 0, w - 1)), int(np.clip(round(y), 0, h - 1))
        out[j] = padded[yi : yi + size, xi : xi + size]
    return out


def person_edges(image: np.ndarray, box, half: str, mask: np.ndarray | None = None,
                 target: int = EDGE_TARGET) -> tuple[EdgeSet, int]:
    """Edges of the key frame's region and the sampling step used.

    With a silhouette mask only edges on the person are kept (the studio's "erase background
    edges" does the same by hand), and the step is chosen so that the person gets about
    ``target`` points; frames are then sampled with the same step, so that both sides have
    the same density along their edges.
    """
    region = half if half in ("upper", "lower") else "whole"
    chains = edge_chains(image, box, region=region)
    if mask is not None:
        near = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        kept = []
        for c in chains:
            on = near[c[:, 1], c[:, 0]]
            # split a chain where it leaves the person
            cuts = np.flatnonzero(np.diff(on.astype(np.int8))) + 1
            for piece, flag in zip(np.split(c, cuts), np.split(on, cuts), strict=True):
                if flag[0] and len(piece) >= 8:
                    kept.append(piece)
        chains = kept
    step = step_for(sum(len(c) for c in chains), target)
    return edges_from_chains(chains, step), step


def make_keyframe(image: np.ndarray, joints: np.ndarray, box=None, *, name: str, half: str,
                  skeleton: Skeleton, source: str = "", frame: int = 0,
                  mask: np.ndarray | None = None, target: int = EDGE_TARGET) -> Keyframe:
    """A key frame from a frame, its joints (J, 3) and the region of interest (default: the
    torso-anchored ``body_box`` of the joints)."""
    h, w = image.shape[:2]
    joints = np.asarray(joints, dtype=np.float64).copy()
    roi = pad_box(body_box(joints, skeleton) if box is None else box, 0, (w, h))
    joints[:, 2] = (joints[:, 2] > 0).astype(float)
    edges, step = person_edges(image, roi, half, mask, target)
    radius = SUPPORT_RADIUS * (roi[3] - roi[1])
    support = support_points(edges, joints, half_joints(skeleton, half), radius)
    x0, y0, x1, y1 = (int(round(v)) for v in roi)
    silhouettes = ()
    if mask is not None:
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                       cv2.CHAIN_APPROX_SIMPLE)
        silhouettes = tuple(c[:, 0, :].astype(np.float64) for c in contours if len(c) >= 3)
    return Keyframe(name=name, half=half, source=source, frame=frame, box=roi, edges=edges,
                    joints=joints, support=support, crop=image[y0:y1, x0:x1].copy(),
                    silhouettes=silhouettes, patches=colour_patches(image, joints), step=step)


def mirror_keyframe(k: Keyframe, skeleton: Skeleton) -> Keyframe:
    """The mirror image of a key frame about its box's vertical centre line.

    Edge points and joints are reflected, left and right joints swap names (the joint that
    was the right wrist is now the left wrist), and so do their support points and patches.
    For left-handed players and people walking the other way.
    """
    x0, _, x1, _ = k.box
    axis = 0.5 * (x0 + x1)
    swap = list(skeleton.mirror)
    joints = k.joints[swap].copy()
    joints[:, 0] = 2 * axis - joints[:, 0]
    crop = None if k.crop is None else np.ascontiguousarray(k.crop[:, ::-1])
    patches = None if k.patches is None else np.ascontiguousarray(k.patches[swap][:, :, ::-1])
    silhouettes = tuple(np.column_stack([2 * axis - s[:, 0], s[:, 1]]) for s in k.silhouettes)
    return Keyframe(name=f"{k.name}_mirrored", half=k.half, source=k.source, frame=k.frame,
                    box=k.box, edges=k.edges.mirrored(axis), joints=joints,
                    support=tuple(k.support[j] for j in swap), crop=crop,
                    silhouettes=silhouettes, patches=patches, mirrored=not k.mirrored,
                    step=k.step)


def with_mirrors(library, skeleton: Skeleton | None = None):
    """The library plus a mirrored copy of every key frame that is not a mirror and has none."""
    from ..model import Library

    sk = skeleton or library.skeleton
    names = set(library.names())
    extra = tuple(mirror_keyframe(k, sk) for k in library.keyframes
                  if not k.mirrored and f"{k.name}_mirrored" not in names)
    return Library(library.skeleton, library.keyframes + extra, library.settings)


def merge_libraries(libraries) -> tuple[Library, list[str]]:
    """One library of every key frame of ``libraries`` (several people's exemplars of each
    phase: the key-frame choice picks one per frame), and notes of what was renamed.

    The skeletons must have the same joints (in any order: key frames are reordered to the
    first's). A key frame whose name is taken gets its source video's name appended
    (``upper_top`` -> ``upper_top_swing2``), a number after that if needed; its stroke (the
    key frames of its source) stays together, as detection reads it."""
    from dataclasses import replace

    libraries = list(libraries)
    if not libraries:
        raise ValueError("give at least one library to merge")
    first = libraries[0].skeleton
    out, notes, taken = [], [], set()
    for n, lib in enumerate(libraries):
        order = _joint_order(first, lib.skeleton, n)
        for k in lib.keyframes:
            if order is not None:
                k = replace(k, joints=k.joints[order], support=tuple(k.support[i] for i in order),
                            patches=None if k.patches is None else k.patches[order])
            name = k.name
            if name in taken:
                stem = "".join(c if c.isalnum() or c in "-_" else "_"
                               for c in Path(k.source).stem) or f"library{n + 1}"
                name, i = f"{k.name}_{stem}", 2
                while name in taken:
                    name, i = f"{k.name}_{stem}_{i}", i + 1
                notes.append(f"{k.name} of library {n + 1} ({k.source}:{k.frame}) renamed "
                             f"{name}: the name was taken")
            taken.add(name)
            out.append(replace(k, name=name) if name != k.name else k)
    return Library(first, tuple(out)), notes


def _joint_order(first: Skeleton, other: Skeleton, n: int) -> list[int] | None:
    """Indices that put ``other``'s joints in ``first``'s order (None: already so)."""
    if tuple(other.joints) == tuple(first.joints):
        return None
    if sorted(other.joints) != sorted(first.joints):
        raise ValueError(f"library {n + 1}'s skeleton has joints {list(other.joints)}, the "
                         f"first's {list(first.joints)}: they cannot be merged")
    return [other.joints.index(j) for j in first.joints]
