"""Coarse localisation of the person in every frame, from the key frames' appearance.

Normalised cross-correlation (cv2.matchTemplate, TM_CCOEFF_NORMED) of grey templates of the
head and torso (the parts that change least during a stroke) cut from the key frames, in a
window around the previous position; a global search when the score drops. The region of
interest is placed relative to the matched torso as in the key frames. The robust
head/body particle tracker of the paper comes later; this one needs no user help.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from ..model import Keyframe, Skeleton

CORE_JOINTS = ("head", "neck", "r_shoulder", "l_shoulder", "r_hip", "l_hip")
SEARCH = 0.25  # search window half size, x the box height
LOST = 0.35  # below this score the next frame is searched globally


@dataclass(frozen=True)
class Template:
    image: np.ndarray  # grey
    core_to_box: np.ndarray  # (4,) box corners minus the core's top-left corner


def _grey(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def templates_from_keyframes(keyframes: Iterable[Keyframe], skeleton: Skeleton,
                             images: dict[str, np.ndarray] | None = None) -> list[Template]:
    """Head-and-torso templates of key frames that see those joints (from their crops)."""
    ids = [skeleton.index(n) for n in CORE_JOINTS if n in skeleton.joints]
    out = []
    for k in keyframes:
        if k.crop is None:
            continue
        pts = k.joints[ids]
        pts = pts[pts[:, 2] > 0, :2]
        if len(pts) < 3:
            continue
        x0, y0, x1, y1 = k.box
        pad = 0.04 * (y1 - y0)
        cx0, cy0 = pts.min(axis=0) - pad
        cx1, cy1 = pts.max(axis=0) + pad
        # template coordinates inside the crop
        tx0, ty0 = int(max(cx0 - x0, 0)), int(max(cy0 - y0, 0))
        tx1, ty1 = int(min(cx1 - x0, k.crop.shape[1])), int(min(cy1 - y0, k.crop.shape[0]))
        if tx1 - tx0 < 8 or ty1 - ty0 < 8:
            continue
        tpl = _grey(k.crop)[ty0:ty1, tx0:tx1]
        corner = np.array([x0 + tx0, y0 + ty0])
        out.append(Template(tpl.copy(), np.array([x0, y0, x1, y1]) - np.tile(corner, 2)))
    return out


def _best(grey: np.ndarray, templates: list[Template], window):
    h, w = grey.shape
    wx0, wy0, wx1, wy1 = (int(v) for v in window)
    wx0, wy0, wx1, wy1 = max(wx0, 0), max(wy0, 0), min(wx1, w), min(wy1, h)
    best = (-2.0, None, None)
    for t in templates:
        th, tw = t.image.shape
        if wx1 - wx0 < tw or wy1 - wy0 < th:
            continue
        res = cv2.matchTemplate(grey[wy0:wy1, wx0:wx1], t.image, cv2.TM_CCOEFF_NORMED)
        _, score, _, loc = cv2.minMaxLoc(res)
        if score > best[0]:
            best = (score, np.array([wx0 + loc[0], wy0 + loc[1]], float), t)
    return best


def localise(frames: Iterable[np.ndarray], templates: list[Template],
             known: dict[int, tuple] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Region of interest (N, 4) and match score (N,) per frame.

    ``known`` maps frame indices to boxes the user drew (key frames): used as they are.
    """
    if not templates:
        raise ValueError("no key frame has a crop with the head and torso joints to track")
    known = known or {}
    boxes, scores = [], []
    corner = None
    for f, frame in enumerate(frames):
        grey = _grey(frame)
        h, w = grey.shape
        if f in known:
            box = np.asarray(known[f], float)
            boxes.append(box)
            scores.append(1.0)
            corner = None
            continue
        size = max(t.core_to_box[3] - t.core_to_box[1] for t in templates)
        if corner is None:
            window = (0, 0, w, h)
        else:
            r = SEARCH * size
            th, tw = templates[0].image.shape
            window = (corner[0] - r, corner[1] - r, corner[0] + tw + r, corner[1] + th + r)
        score, loc, tpl = _best(grey, templates, window)
        if tpl is None or (score < LOST and corner is not None):
            score, loc, tpl = _best(grey, templates, (0, 0, w, h))
        if tpl is None:
            boxes.append(boxes[-1] if boxes else np.array([0, 0, w, h], float))
            scores.append(0.0)
            continue
        boxes.append(np.tile(loc, 2) + tpl.core_to_box)
        scores.append(float(score))
        corner = loc if score >= LOST else None
    return np.array(boxes), np.array(scores)
