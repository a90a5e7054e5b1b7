"""Key frames from the studio's specs: made from a frame of the video, or imported."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from ..io.library import read_library
from ..model import Keyframe, Skeleton
from ..track.keyframes import (
    SUPPORT_RADIUS,
    body_box,
    half_joints,
    make_keyframe,
    support_points,
)

_LIBRARIES: dict[Path, object] = {}
IMPORTED_NAME = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]*\.kfl$")


def imported_path(project: Path, file) -> Path:
    """The path of an imported library, confined to the project's imported/ folder."""
    if not isinstance(file, str) or not IMPORTED_NAME.match(file):
        raise ValueError(f"an imported library must be a plain .kfl name inside the project, "
                         f"got {file!r}")
    return Path(project) / "imported" / file


def silhouette_mask(spec: dict, size: tuple[int, int]) -> np.ndarray | None:
    """The closed silhouette polygon as a mask (H, W) bool, or None."""
    if not spec.get("closed") or len(spec.get("silhouette", [])) < 3:
        return None
    mask = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(mask, [np.round(np.array(spec["silhouette"])).astype(np.int32)], 1)
    return mask.astype(bool)


def _erase(k: Keyframe, boxes, skeleton: Skeleton) -> Keyframe:
    if not boxes:
        return k
    pts = k.edges.points
    keep = np.ones(len(pts), bool)
    for x0, y0, x1, y1 in boxes:
        x0, x1 = sorted((x0, x1))
        y0, y1 = sorted((y0, y1))
        keep &= ~((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1))
    edges = k.edges.subset(keep)
    radius = SUPPORT_RADIUS * (k.box[3] - k.box[1])
    return replace(k, edges=edges, support=support_points(edges, k.joints,
                                                          half_joints(skeleton, k.half), radius))


def build_keyframe(spec: dict, image_of, skeleton: Skeleton, imported_dir: Path,
                   video: str) -> Keyframe:
    """The Keyframe a spec describes; a ValueError names what is missing."""
    joints = np.asarray(spec["joints"], dtype=np.float64)
    if spec.get("imported"):
        path = imported_path(Path(imported_dir).parent, spec["imported"]["file"])
        if path not in _LIBRARIES:
            _LIBRARIES[path] = read_library(path)
        k = _LIBRARIES[path].get(spec["imported"]["name"])
        k = replace(k, name=spec["name"], half=spec["half"])
        if not np.allclose(joints, k.joints):
            radius = SUPPORT_RADIUS * (k.box[3] - k.box[1])
            k = replace(k, joints=joints, support=support_points(
                k.edges, joints, half_joints(skeleton, k.half), radius))
        return _erase(k, spec.get("erase"), skeleton)
    image = image_of(int(spec["frame"]))
    box = spec.get("box")
    if box is None:
        need = [skeleton.index(n) for n in ("neck", "r_shoulder", "l_shoulder", "r_hip", "l_hip")]
        if (joints[need, 2] <= 0).any():
            raise ValueError(f"key frame {spec['name']!r}: place the neck, shoulders and hips, "
                             "or draw its region of interest (shift-drag)")
        box = body_box(joints, skeleton)
    mask = silhouette_mask(spec, (image.shape[1], image.shape[0]))
    k = make_keyframe(image, joints, box, name=spec["name"], half=spec["half"],
                      skeleton=skeleton, source=Path(video).name, frame=int(spec["frame"]),
                      mask=mask)
    return _erase(k, spec.get("erase"), skeleton)
