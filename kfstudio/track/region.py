"""The region of interest that follows the person: anchors, a person finder and median flow,
fused over time.

Observations of the region come from three sources: the video's own key frames and boxes
the user gives (anchors: they fix their frame), and OpenCV's HOG people detector (Dalal &
Triggs 2005; no download), which does not depend on the key frames' clothes or background.
Between observations the region moves with the person by median flow (Kalal, Mikolajczyk &
Matas 2010): features in the box's core tracked by pyramidal Lucas-Kanade forwards and
backwards, those whose round trip returns within a pixel or so kept, the box moved and
scaled by their medians. A Kalman/RTS smoother (``fusion``) fuses the two: forward and
backward from every anchor, weighted by the variances, with false detections down-weighted
by a Student-t. Each frame gets a box, its source and a confidence from the smoothed
variance.

Boxes here are kfstudio's regions of interest, anchored on the torso like the key frames'
(``keyframes.body_box``); person boxes (tight, as COCO's bbox or a user's drawing) and the
detector's windows are mapped to them with ratios measured on a rendered training sequence
(the sample, ``benchmarks/region_boxes.py``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from .flow import scaled_grey
from .fusion import robust_smooth
from .keyframes import BOX_BOTTOM, BOX_SIDE, BOX_TOP

REGION_SOURCES = ("none", "keyframe", "user", "detected", "tracked", "template")
ASPECT = 2 * BOX_SIDE / (BOX_TOP + 1 + BOX_BOTTOM)  # width / height of a region of interest
# person box -> region: centre shifted up by dy x height, height scaled by h (medians over
# the sample's 750 frames; a HOG window pads the person, so its ratio is smaller)
PERSON_TO_REGION = {"dy": -0.10, "h": 1.22}
WINDOW_TO_REGION = {"dy": -0.094, "h": 0.853}
CORE = (0.30, 0.15, 0.70, 0.70)  # the box's part that holds the head and torso (fractions)
WORK_SIDE = 480  # frames are tracked at this longer side at most (px)
DETECT_HEIGHT = 360  # smaller frames are upscaled for the detector (people >= 96 px tall)


@dataclass(frozen=True)
class RegionConfig:
    """Parameters of the region tracker (lengths x the box height unless said otherwise).

    Attributes:
        detect: run the person finder: "always", "never" or "auto" (only when there is no
            anchor, i.e. no own key frame and no user box).
        detect_stride: run it on every n-th frame where anchors fix the region (own key
            frames, a user's boxes), before the first anchor and after the last: every 10th
            frame instead of every 5th kept upper-body PCK@0.2 within 0.005 on every clip
            of the accuracy report's speed curve, and every 5th lost golf swing 3 0.029,
            all of it in the finish after its last key frame (arms over the head: the
            finder's boxes pull the region off; docs/accuracy.md).
        detect_stride_between: ... between the first anchor and the last, where anchored
            motion checks a detection from both sides: every 5th frame there took the
            correction loop from two key frames at the ends (three simulated annotators)
            to fewer clicks (docs/studio.md).
        detect_stride_alone: ... where nothing anchors it (another person's video with a
            library): the detector is then the region's only observation, and every 10th
            frame lost up to 0.065 on the foreign golf pairs (docs/cross-person.md).
        detection_sd: spread of a detection's centre about the true region's.
        detection_scale_sd: spread of its log height.
        min_detection: detector scores below this are ignored.
        anchor_sd: spread of an anchor (px): next to nothing, so that an anchor fixes its
            frame and splits the video into parts that do not affect each other (an error
            never outlives the next anchor, and a new anchor changes only its part).
        flow_sd: per-step spread of median-flow translation beyond its forward-backward
            error (px at the working scale).
        flow_scale_sd: per-step spread of its log scale.
        lost_sd: per-step spread when median flow fails (too few points come back).
        fb_max: a feature whose forward-backward error exceeds this (px) is dropped.
        confident_sd: the smoothed sd (x height) at which confidence is 1/e.
        grow: grow a detector window that holds only part of a person (``grow_windows``).
        refit: where nothing anchors the regions, scale and shift them all by what brings
            them nearest the key frames' look (``track.region_fit``).
    """

    detect: str = "always"
    detect_stride: int = 10
    detect_stride_between: int = 5
    detect_stride_alone: int = 5
    detection_sd: float = 0.08
    detection_scale_sd: float = 0.12
    min_detection: float = 0.3
    anchor_sd: float = 1e-3
    flow_sd: float = 0.3
    flow_scale_sd: float = 0.01
    lost_sd: float = 0.15
    fb_max: float = 1.5
    confident_sd: float = 0.05
    grow: bool = True
    refit: bool = True

    def __post_init__(self) -> None:
        if self.detect not in ("always", "never", "auto"):
            raise ValueError(f"detect must be always, never or auto, got {self.detect!r}")
        strides = (self.detect_stride, self.detect_stride_between, self.detect_stride_alone)
        if min(strides) < 1:
            raise ValueError("detect_stride, detect_stride_between and detect_stride_alone "
                             f"must be >= 1, got {strides}")


@dataclass(frozen=True, eq=False)
class Regions:
    """Per frame: box (N, 4) x0, y0, x1, y1 in image pixels, clipped to the image; source
    (N,) index into REGION_SOURCES; confidence (N,) in [0, 1]. ``fitted``: the (scale, dy,
    dx) every box was brought to the key frames' look by (``track.region_fit``), and
    ``before_fit`` the boxes as found; both None when not moved. ``searched``: (N,) bool,
    the frames the person finder searched (None: not recorded, as for boxes given)."""

    boxes: np.ndarray
    source: np.ndarray
    confidence: np.ndarray
    fitted: tuple[float, float, float] | None = None
    before_fit: np.ndarray | None = None
    searched: np.ndarray | None = None

    def source_names(self) -> list[str]:
        return [REGION_SOURCES[int(s)] for s in self.source]

    def found_share(self) -> float | None:
        """Share of the frames the person finder searched on which it found the person (its
        detection is that frame's observation): how much of the region of a video without
        anchors was observed rather than followed by motion from a few detections
        (``track.fit``). None where it searched none, or where a key frame or the user
        anchors the region."""
        anchored = np.isin(self.source, [REGION_SOURCES.index("keyframe"),
                                         REGION_SOURCES.index("user")])
        if self.searched is None or not np.any(self.searched) or anchored.any():
            return None
        at = np.asarray(self.searched, bool)
        return float(np.mean(self.source[at] == REGION_SOURCES.index("detected")))


# -- boxes as (centre x, centre y, log width, log height) ----------------------------------
def to_state(boxes) -> np.ndarray:
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    w = np.maximum(b[:, 2] - b[:, 0], 1e-3)
    h = np.maximum(b[:, 3] - b[:, 1], 1e-3)
    return np.column_stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2, np.log(w),
                            np.log(h)])


def from_state(state) -> np.ndarray:
    s = np.asarray(state, np.float64).reshape(-1, 4)
    w, h = np.exp(s[:, 2]), np.exp(s[:, 3])
    return np.column_stack([s[:, 0] - w / 2, s[:, 1] - h / 2, s[:, 0] + w / 2, s[:, 1] + h / 2])


def person_to_region(boxes, ratios=PERSON_TO_REGION) -> np.ndarray:
    """Regions of interest (N, 4) for person boxes (N, 4) (tight, or a detector's windows
    with ``WINDOW_TO_REGION``)."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    hp = b[:, 3] - b[:, 1]
    if np.any(hp <= 0) or np.any(b[:, 2] <= b[:, 0]):
        raise ValueError("a person box must have x1 > x0 and y1 > y0")
    cx, cy = (b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2 + ratios["dy"] * hp
    h = ratios["h"] * hp
    w = ASPECT * h
    return np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])


def clip_boxes(boxes, size: tuple[int, int]) -> np.ndarray:
    """Boxes clipped to an image of ``size`` (w, h); a box wholly outside becomes a 1 px box
    at the nearest border (it holds no edge points, which is then counted)."""
    w, h = size
    b = np.array(boxes, np.float64).reshape(-1, 4)
    b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0, w)
    b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0, h)
    b[:, 2] = np.maximum(b[:, 2], np.minimum(b[:, 0] + 1, w))
    b[:, 0] = np.minimum(b[:, 0], b[:, 2] - 1)
    b[:, 3] = np.maximum(b[:, 3], np.minimum(b[:, 1] + 1, h))
    b[:, 1] = np.minimum(b[:, 1], b[:, 3] - 1)
    return b


def box_iou(a, b) -> np.ndarray:
    """IoU (N,) of boxes a and b (N, 4)."""
    a, b = np.asarray(a, np.float64).reshape(-1, 4), np.asarray(b, np.float64).reshape(-1, 4)
    iw = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    inter = iw * ih
    area = lambda c: (c[:, 2] - c[:, 0]) * (c[:, 3] - c[:, 1])  # noqa: E731
    return inter / np.maximum(area(a) + area(b) - inter, 1e-9)


# -- median flow -----------------------------------------------------------------------------
LK = {"winSize": (15, 15), "maxLevel": 3,
      "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)}


@dataclass(frozen=True)
class Motion:
    """Median-flow motion of a box from one frame to the next: translation (px), log scale,
    the median forward-backward error of the kept points (px) and whether it held."""

    dx: float
    dy: float
    dlog: float
    fb: float
    ok: bool


def _core_points(grey: np.ndarray, box) -> np.ndarray:
    h, w = grey.shape
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    cx0, cy0 = int(max(x0 + CORE[0] * bw, 0)), int(max(y0 + CORE[1] * bh, 0))
    cx1, cy1 = int(min(x0 + CORE[2] * bw, w)), int(min(y0 + CORE[3] * bh, h))
    if cx1 - cx0 < 4 or cy1 - cy0 < 4:
        return np.zeros((0, 2), np.float32)
    mask = np.zeros_like(grey)
    mask[cy0:cy1, cx0:cx1] = 255
    pts = cv2.goodFeaturesToTrack(grey, 80, 0.01, 3, mask=mask)
    if pts is None or len(pts) < 12:  # little texture: a regular grid, as median flow does
        gx, gy = np.meshgrid(np.linspace(cx0, cx1 - 1, 10), np.linspace(cy0, cy1 - 1, 10))
        return np.column_stack([gx.ravel(), gy.ravel()]).astype(np.float32)
    return pts.reshape(-1, 2).astype(np.float32)


def median_flow(prev: np.ndarray, cur: np.ndarray, box, fb_max: float = 1.5) -> Motion:
    """Motion of the content of ``box`` from grey image ``prev`` to ``cur``."""
    p0 = _core_points(prev, box)
    if len(p0) < 8:
        return Motion(0.0, 0.0, 0.0, np.inf, False)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0.reshape(-1, 1, 2), None, **LK)
    p2, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, None, **LK)
    p1, p2 = p1.reshape(-1, 2), p2.reshape(-1, 2)
    fb = np.hypot(*(p2 - p0).T)
    good = (st1.ravel() > 0) & (st2.ravel() > 0) & np.isfinite(fb)
    good &= fb <= max(fb_max, np.median(fb[good]) if good.any() else 0)
    if good.sum() < 8:
        return Motion(0.0, 0.0, 0.0, np.inf, False)
    a, b = p0[good].astype(np.float64), p1[good].astype(np.float64)
    d = np.median(b - a, axis=0)
    i, j = np.triu_indices(len(a), 1)
    da, db = np.hypot(*(a[i] - a[j]).T), np.hypot(*(b[i] - b[j]).T)
    keep = da > 4
    dlog = float(np.median(np.log(db[keep] / da[keep]))) if keep.any() else 0.0
    return Motion(float(d[0]), float(d[1]), float(np.clip(dlog, -0.1, 0.1)),
                  float(np.median(fb[good])), True)


# -- the person finder --------------------------------------------------------------------------
_HOG: list = []


def _hog() -> cv2.HOGDescriptor:
    if not _HOG:
        if not hasattr(cv2, "HOGDescriptor"):
            raise RuntimeError(f"OpenCV {cv2.__version__} has no HOGDescriptor (5.x wheels "
                               "dropped it); kfstudio needs opencv-python-headless 4.x")
        hog = cv2.HOGDescriptor()
        hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        _HOG.append(hog)
    return _HOG[0]


GROW_THRESHOLD = -1.0  # the second, permissive pass whose windows may hold a part's person
GROW_HEIGHT = (1.2, 3.0)  # a window that holds a detection is this many times its height ...
GROW_INSIDE = 0.8  # ... and holds at least this share of its area


def _windows(image: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's detectMultiScale at ``threshold``: grouped windows (M, 4) x0, y0, x1, y1 and
    their scores, sorted. The reference of ``_window_passes``, which the person finder
    uses."""
    rects, scores = _hog().detectMultiScale(image, hitThreshold=threshold, winStride=(8, 8),
                                            padding=(8, 8), scale=1.05)
    return _sorted_windows(np.asarray(rects, np.float64).reshape(-1, 4),
                           np.ravel(scores).astype(np.float64))


def _sorted_windows(rects: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y, w, h) rectangles as boxes (M, 4), best score first."""
    if len(rects) == 0:
        return np.zeros((0, 4)), np.zeros(0)
    boxes = np.column_stack([rects[:, :2], rects[:, :2] + rects[:, 2:]])
    # OpenCV searches the scales in parallel and returns the windows in the order its
    # threads finished: sorted here, so that ties (the tallest window, the best score) are
    # broken the same way on every run and a region never depends on thread timing
    order = np.lexsort((boxes[:, 3], boxes[:, 2], boxes[:, 1], boxes[:, 0], -scores))
    return boxes[order], scores[order]


# -- both detector passes from one scan ----------------------------------------------------------
# detectMultiScale scans an image pyramid, keeps every window scoring >= its threshold, groups
# them and clips the groups to the image. The permissive pass's windows are a superset of the
# first pass's with the same scores, so one scan at GROW_THRESHOLD gives both: its windows
# grouped as they are and, those >= 0, grouped again (the region stage 2.2 -> 1.4 s on the
# sample's first 300 frames). Every step below is OpenCV 4's own (objdetect/hog.cpp:
# the pyramid's levels, HOGInvoker's resize and window, HOGDescriptor::groupRectangles,
# clipObjects), and ``tests/test_region.py`` checks the result equals detectMultiScale's on
# real frames.
HOG_WIN = (64, 128)
HOG_SCALE = 1.05
HOG_LEVELS = 64
HOG_EPS = 0.2  # the grouping's similarity
HOG_GROUP = 2  # a group needs more than this many windows
GROUP_BLOCK = 256  # windows compared with all others at once (memory: block x n x 8 bytes)


def _pyramid(size: tuple[int, int]) -> list[float]:
    """The scales detectMultiScale scans an image of ``size`` (w, h) at: powers of HOG_SCALE
    while the scaled image still holds a window (at most HOG_LEVELS; at least 1)."""
    out, scale = [], 1.0
    for k in range(HOG_LEVELS):
        out.append(scale)
        if (_cv_round(size[0] / scale) < HOG_WIN[0]
                or _cv_round(size[1] / scale) < HOG_WIN[1]):
            return out[:max(k, 1)]
        scale *= HOG_SCALE
    return out


def _cv_round(x):
    return np.rint(x).astype(np.int64) if isinstance(x, np.ndarray) else int(np.rint(x))


def _level(image: np.ndarray, scale: float, threshold: float):
    """Windows (n, 4) x, y, w, h and scores of one pyramid level."""
    h, w = image.shape[:2]
    size = (_cv_round(w / scale), _cv_round(h / scale))
    small = image if size == (w, h) else cv2.resize(image, size,
                                                    interpolation=cv2.INTER_LINEAR_EXACT)
    found, weights = _hog().detect(small, hitThreshold=threshold, winStride=(8, 8),
                                   padding=(8, 8))
    found = np.asarray(found, np.float64).reshape(-1, 2)
    rects = np.column_stack([_cv_round(found * scale).reshape(-1, 2),
                             np.full((len(found), 2), [_cv_round(HOG_WIN[0] * scale),
                                                       _cv_round(HOG_WIN[1] * scale)])])
    return rects.astype(np.float64).reshape(-1, 4), np.ravel(weights).astype(np.float64)


def _scan(image: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Every window of the pyramid scoring >= ``threshold`` (x, y, w, h; ungrouped); the
    levels run in threads (OpenCV releases the GIL), as detectMultiScale runs them; the
    threads are the call's own (a pool kept in the module would be dead in a forked child)."""
    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
        found = list(pool.map(lambda s: _level(image, s, threshold),
                              _pyramid((image.shape[1], image.shape[0]))))
    return (np.vstack([r for r, _ in found]), np.concatenate([w for _, w in found]))


def group_windows(rects: np.ndarray, scores: np.ndarray, size: tuple[int, int],
                  group: int = HOG_GROUP, eps: float = HOG_EPS):
    """OpenCV's grouping of detector windows (x, y, w, h) (n, 4): classes of windows joined
    by similarity (each side within eps x their mean smaller size, transitively), each
    class's mean window (rounded) with its best score, kept if more than ``group`` windows
    made it and it does not lie inside a stronger class's window; clipped to the image of
    ``size`` (w, h). Returns (x, y, w, h) (m, 4) and scores (m,)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    r = np.asarray(rects, np.float64).reshape(-1, 4)
    n = len(r)
    if n == 0:
        return np.zeros((0, 4)), np.zeros(0)
    x, y, w, h = r.T
    rows, cols = [], []
    for a in range(0, n, GROUP_BLOCK):  # in blocks of rows: a 4K frame gives ~3,000 windows
        b = slice(a, min(a + GROUP_BLOCK, n))
        delta = eps * (np.minimum.outer(w[b], w) + np.minimum.outer(h[b], h)) * 0.5
        similar = ((np.abs(np.subtract.outer(x[b], x)) <= delta)
                   & (np.abs(np.subtract.outer(y[b], y)) <= delta)
                   & (np.abs(np.subtract.outer(x[b] + w[b], x + w)) <= delta)
                   & (np.abs(np.subtract.outer(y[b] + h[b], y + h)) <= delta))
        i, j = np.nonzero(similar)
        rows.append(i + a)
        cols.append(j)
    i, j = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(i), np.int8), (i, j)), shape=(n, n))
    n_cls, label = connected_components(graph, directed=False)
    count = np.bincount(label, minlength=n_cls)
    mean = np.column_stack([np.bincount(label, weights=r[:, i], minlength=n_cls)
                            for i in range(4)]) / count[:, None]
    g = _cv_round(mean).astype(np.float64)
    best = np.full(n_cls, -np.inf)
    np.maximum.at(best, label, np.asarray(scores, np.float64))
    big = count > group
    dx, dy = _cv_round(g[:, 2] * eps), _cv_round(g[:, 3] * eps)
    # inside[i, j]: class i's window lies in class j's, which outweighs it
    inside = ((g[:, None, 0] >= g[None, :, 0] - dx[None])
              & (g[:, None, 1] >= g[None, :, 1] - dy[None])
              & (g[:, None, 0] + g[:, None, 2] <= g[None, :, 0] + g[None, :, 2] + dx[None])
              & (g[:, None, 1] + g[:, None, 3] <= g[None, :, 1] + g[None, :, 3] + dy[None])
              & ((count[None, :] > np.maximum(3, count[:, None])) | (count[:, None] < 3)))
    np.fill_diagonal(inside, False)
    keep = big & ~(inside & big[None, :]).any(axis=1)
    g, best = g[keep], best[keep]
    x0, y0 = np.maximum(g[:, 0], 0), np.maximum(g[:, 1], 0)
    x1 = np.minimum(g[:, 0] + g[:, 2], size[0])
    y1 = np.minimum(g[:, 1] + g[:, 3], size[1])
    seen = (x1 > x0) & (y1 > y0)
    return (np.column_stack([x0, y0, x1 - x0, y1 - y0])[seen], best[seen])


def _window_passes(image: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """The detector's windows and scores at threshold 0, and its permissive pass's windows
    (GROW_THRESHOLD), from one scan: ``_windows`` at both thresholds."""
    size = (image.shape[1], image.shape[0])
    rects, scores = _scan(image, GROW_THRESHOLD)
    sure = scores >= 0.0
    first = _sorted_windows(*group_windows(rects[sure], scores[sure], size))
    if len(first[0]) == 0:
        return first, np.zeros((0, 4))
    return first, _sorted_windows(*group_windows(rects, scores, size))[0]


def grow_windows(windows: np.ndarray, larger: np.ndarray) -> np.ndarray:
    """Each detector window (M, 4) replaced by the tallest of ``larger`` (L, 4) that holds
    it (GROW_INSIDE of its area) and is GROW_HEIGHT times as tall, if any.

    The people detector was trained on upright pedestrians: on a golfer bent over the ball
    its best window is her legs (hip to feet look like a walker), and a window over the
    whole person scores below zero. A permissive pass finds that window; a window that
    holds a detection and is up to 3 times taller is the person the part belongs to.
    Measured against the reference region on the real golf swings (``docs/cross-person.md``):
    median IoU 0.14 -> 0.73 on golfer 1, unchanged (0.57, 0.67) on golfers 2 and 3."""
    out = np.array(windows, np.float64).reshape(-1, 4)
    big = np.asarray(larger, np.float64).reshape(-1, 4)
    if not len(big):
        return out
    order = np.argsort(-(big[:, 3] - big[:, 1]))
    for i, w in enumerate(out):
        h = w[3] - w[1]
        iw = np.clip(np.minimum(big[:, 2], w[2]) - np.maximum(big[:, 0], w[0]), 0, None)
        ih = np.clip(np.minimum(big[:, 3], w[3]) - np.maximum(big[:, 1], w[1]), 0, None)
        ratio = (big[:, 3] - big[:, 1]) / max(h, 1e-9)
        ok = ((iw * ih >= GROW_INSIDE * (w[2] - w[0]) * h) & (ratio > GROW_HEIGHT[0])
              & (ratio < GROW_HEIGHT[1]))
        holding = order[ok[order]]  # tallest first
        if len(holding):
            out[i] = big[holding[0]]
    return out


def detect_people(image: np.ndarray, grow: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """HOG people in an image: region boxes (M, 4) and scores (M,) (windows grown to the
    whole person, ``grow_windows``)."""
    h = image.shape[0]
    up = max(1.0, DETECT_HEIGHT / h)
    img = cv2.resize(image, None, fx=up, fy=up) if up > 1 else image
    (windows, scores), larger = _window_passes(img) if grow else (_windows(img, 0.0), None)
    if len(windows) == 0:
        return np.zeros((0, 4)), np.zeros(0)
    if larger is not None:
        windows = grow_windows(windows, larger)
    return person_to_region(windows / up, WINDOW_TO_REGION), scores


def associate(detections: dict[int, tuple[np.ndarray, np.ndarray]], miss: float = 2.0,
              min_score: float = 0.3) -> dict[int, tuple[np.ndarray, float]]:
    """One detection per frame, or none, chosen by dynamic programming so that the chosen
    boxes move smoothly (the person, not a passer-by or a false alarm).

    Cost of a path: per frame -score (or ``miss`` for none); per step between chosen boxes
    the squared centre jump in heights per sqrt(frame gap) / 0.15^2 plus the squared log
    height ratio / 0.2^2.
    """
    frames = sorted(t for t, (b, s) in detections.items() if len(b))
    if not frames:
        return {}
    # states per frame: its detections (score >= min_score) then "none"
    states = []
    for t in frames:
        b, s = detections[t]
        keep = s >= min_score
        states.append((to_state(b[keep]), s[keep]))
    cost = [np.append(-s, miss) for _, s in states]
    back: list[np.ndarray] = [np.zeros(len(cost[0]), np.int64)]
    total = cost[0]
    last_box: list[np.ndarray] = [np.vstack([st, np.full((1, 4), np.nan)]) for st, _ in states]
    for i in range(1, len(frames)):
        gap = frames[i] - frames[i - 1]
        prev, cur = last_box[i - 1], last_box[i]
        trans = np.zeros((len(prev), len(cur)))
        for a in range(len(prev)):
            for b in range(len(cur)):
                if np.isnan(prev[a, 0]) or np.isnan(cur[b, 0]):
                    continue
                h = np.exp(0.5 * (prev[a, 3] + cur[b, 3]))
                jump = np.hypot(*(cur[b, :2] - prev[a, :2])) / h / np.sqrt(gap)
                trans[a, b] = (jump / 0.15) ** 2 + ((cur[b, 3] - prev[a, 3]) / 0.2) ** 2
        # a "none" state carries the last chosen box forward
        for b in range(len(cur)):
            if np.isnan(cur[b, 0]):
                continue
            for a in range(len(prev)):
                if np.isnan(prev[a, 0]):
                    trans[a, b] = 0.0
        step = total[:, None] + trans
        back.append(np.argmin(step, axis=0))
        total = step.min(axis=0) + cost[i]
        # none states inherit the box of their best predecessor
        best_none = int(back[-1][-1])
        cur[-1] = prev[best_none]
    path = [int(np.argmin(total))]
    for i in range(len(frames) - 1, 0, -1):
        path.append(int(back[i][path[-1]]))
    path.reverse()
    out = {}
    for t, (st, s), k in zip(frames, states, path, strict=True):
        if k < len(s):
            out[t] = (from_state(st[k])[0], float(s[k]))
    return out


# -- fusion ----------------------------------------------------------------------------------
def _work_scale(size: tuple[int, int]) -> float:
    return min(1.0, WORK_SIDE / max(size))


def finder_frames(anchors, config: RegionConfig) -> Callable[[int], bool]:
    """Whether the person finder runs on frame t: every ``detect_stride_between``-th frame
    between the first anchor and the last, every ``detect_stride``-th before and after them,
    every ``detect_stride_alone``-th where nothing anchors the region."""
    frames = [int(t) for t in anchors if t >= 0]
    if not frames:
        return lambda t: t % config.detect_stride_alone == 0
    first, last = min(frames), max(frames)

    def finds(t: int) -> bool:
        inside = first < t < last
        return t % (config.detect_stride_between if inside else config.detect_stride) == 0

    return finds


def follow_regions(frames: Iterable[np.ndarray], size: tuple[int, int],
                   anchors: dict[int, tuple[np.ndarray, str]], *,
                   config: RegionConfig | None = None,
                   fallback: Callable[[], np.ndarray] | None = None,
                   progress: Callable[[int, int], None] | None = None,
                   n_frames: int | None = None,
                   reread: Callable[[], Iterable[np.ndarray]] | None = None) -> Regions:
    """The region of interest of every frame.

    frames: the video's frames (BGR or grey), read once.
    anchors: frame -> (region box, source) fixed by the user or a key frame ("keyframe",
        "user").
    fallback: called for boxes (N, 4) when nothing observes any frame (no anchor, no
        detection): the key-frame template localiser.
    reread: the frames again from the start. Given it, and ``n_frames``, a video whose
        work-size grey frames would take more than GREY_BUDGET bytes is read again for
        each motion pass instead of being held (memory flat in the video's length; the
        same regions, ``tests/test_region.py``); without it every grey frame is held.
    """
    config = config or RegionConfig()
    scale = _work_scale(size)
    detect = config.detect == "always" or (config.detect == "auto" and not anchors)
    finds = finder_frames(anchors, config)
    hold = reread is None or not n_frames or n_frames * _grey_bytes(size) <= GREY_BUDGET
    greys, found, n = [], {}, 0
    for t, image in enumerate(frames):
        if detect and finds(t) and image.ndim == 3:
            found[t] = detect_people(image, config.grow)  # searched, whatever it finds
        if hold:
            greys.append(scaled_grey(image, scale))
        n = t + 1
        if progress:
            progress(t + 1, n_frames or 0)
    if n == 0:
        raise ValueError("the video has no frames")
    anchors = {t: a for t, a in anchors.items() if 0 <= t < n}
    chosen = associate(found, min_score=config.min_detection) if found else {}
    obs, var, fixed, source = _observations(n, anchors, chosen, config)
    if not np.isfinite(var).any():
        if fallback is None:
            raise ValueError("nothing locates the person: no key frame of this video, no box "
                             "given and no person detected")
        boxes = clip_boxes(fallback(), size)
        return Regions(boxes, np.full(n, REGION_SOURCES.index("template"), np.uint8),
                       np.full(n, 0.2), searched=_searched(found, n))
    state = _initial_path(obs, var)
    for _ in range(2):  # measure the motion at the current path, smooth, once more
        source_greys = greys if hold else (scaled_grey(im, scale) for im in reread())
        u, q = _motions(source_greys, from_state(state) * scale, config, scale, n)
        state, p, _ = robust_smooth(obs, var, u, q, fixed=fixed)
    sd = np.sqrt(p[:, :2].max(axis=1)) / np.exp(state[:, 3])
    confidence = np.exp(-sd / config.confident_sd)
    src = np.where(source > 0, source, REGION_SOURCES.index("tracked")).astype(np.uint8)
    return Regions(clip_boxes(from_state(state), size), src, confidence,
                   searched=_searched(found, n))


def _searched(found: dict, n: int) -> np.ndarray:
    out = np.zeros(n, bool)
    out[[t for t in found if t < n]] = True
    return out


# A key frame added after the region was tracked anchors it only where the region it had
# is off the key frame's box by more than this x the region's height: where it was right,
# the key frame moves no other frame's region and is matched alone (the speed issue's "a
# new key frame matches only itself"). On the sample the tracked region is within
# 0.006-0.02 x its height of the reference's box on frames 120-500.
REANCHOR = 0.05


def anchoring_frames(own: dict[int, np.ndarray], pinned: set[int] | None,
                     regions: np.ndarray | None, tol: float = REANCHOR,
                     seen: set[int] | None = None) -> set[int]:
    """The frames of the own key frames ``own`` (frame -> box) that anchor the region:
    every one at the first run (``pinned`` None); after that the ``pinned`` ones still key
    frames, and of the others those whose box the region at their frame (``regions``
    (N, 4) of the last run) misses by more than ``tol`` x its height (any side: a box the
    user moved is judged again). Without such regions (a reopened project) the ones
    ``seen`` at an earlier run stay as they were, and the others anchor."""
    if pinned is None:
        return set(own)
    out = {f for f in pinned if f in own}
    for f, box in own.items():
        if f in out:
            continue
        if regions is None or not 0 <= f < len(regions):  # nothing to compare with
            if f not in (seen or ()):
                out.add(f)
            continue
        r = np.asarray(regions[f], np.float64)
        height = max(r[3] - r[1], 1.0)
        if np.abs(np.asarray(box, np.float64) - r).max() > tol * height:
            out.add(f)
    return out


def _observations(n, anchors, chosen, config: RegionConfig):
    obs = np.zeros((n, 4))
    var = np.full((n, 4), np.inf)
    fixed = np.zeros((n, 4), bool)
    source = np.zeros(n, np.uint8)
    for t, (box, score) in chosen.items():
        s = to_state(box)[0]
        h = np.exp(s[3])
        spread = 1.0 / np.sqrt(min(max(score, 0.1), 2.0))  # stronger detections are surer
        obs[t] = s
        var[t] = (np.array([config.detection_sd * h, config.detection_sd * h,
                            config.detection_scale_sd, config.detection_scale_sd])
                  * spread) ** 2
        source[t] = REGION_SOURCES.index("detected")
    for t, (box, kind) in anchors.items():
        s = to_state(box)[0]
        obs[t] = s
        var[t] = np.array([config.anchor_sd, config.anchor_sd, 1e-5, 1e-5]) ** 2
        fixed[t] = True
        source[t] = REGION_SOURCES.index(kind)
    return obs, var, fixed, source


def _initial_path(obs: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Observations carried to the frames between them (nearest observed frame)."""
    seen = np.flatnonzero(np.isfinite(var[:, 0]))
    idx = np.searchsorted(seen, np.arange(len(obs)))
    left = seen[np.clip(idx - 1, 0, len(seen) - 1)]
    right = seen[np.clip(idx, 0, len(seen) - 1)]
    t = np.arange(len(obs))
    nearest = np.where(np.abs(t - left) <= np.abs(right - t), left, right)
    return obs[nearest]


GREY_BUDGET = 128 * 2**20  # bytes of work-size grey frames the region stage may hold
MOTION_BATCH = 64  # frame pairs measured together in threads when the frames stream


def _grey_bytes(size: tuple[int, int]) -> int:
    scale = _work_scale(size)
    return int(round(size[0] * scale)) * int(round(size[1] * scale))


def _motions(greys, boxes_work: np.ndarray, config: RegionConfig, scale: float,
             n: int | None = None):
    """Motion u (N-1, 4) of the state and its variance q, measured at ``boxes_work``.

    ``greys``: a list, or an iterable read once (then ``n`` frames of it, MOTION_BATCH + 1
    held at a time). The frame pairs are independent, so they run in threads (OpenCV
    releases the GIL and runs these small LK problems on one core): 3.5 -> 1.4 ms per pair
    on 2 cores, the same motions as one after the other (``_motions_reference``)."""
    n = len(greys) if n is None else n
    found: list = []
    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
        batch: list[np.ndarray] = []
        start, read = 0, 0  # the frame index of batch[0], the frames read
        for t, grey in enumerate(greys):
            if t >= n:
                break
            batch.append(grey)
            read = t + 1
            if len(batch) == MOTION_BATCH + 1 or t == n - 1:
                found += pool.map(lambda i, b=batch, s=start: median_flow(
                    b[i], b[i + 1], boxes_work[s + i], config.fb_max), range(len(batch) - 1))
                start += len(batch) - 1
                batch = batch[-1:]
    if read != n:
        raise ValueError(f"the video gave {read} frames on a second reading, {n} on the "
                         "first")
    return _motion_arrays(found, boxes_work, config, scale)


def _motions_reference(greys, boxes_work: np.ndarray, config: RegionConfig, scale: float):
    """``_motions`` one pair after the other (its check)."""
    found = [median_flow(greys[t], greys[t + 1], boxes_work[t], config.fb_max)
             for t in range(len(greys) - 1)]
    return _motion_arrays(found, boxes_work, config, scale)


def _motion_arrays(found: list, boxes_work: np.ndarray, config: RegionConfig, scale: float):
    n = len(found) + 1
    u = np.zeros((n - 1, 4))
    q = np.zeros((n - 1, 4))
    for t, m in enumerate(found):
        h = boxes_work[t, 3] - boxes_work[t, 1]
        if m.ok:
            u[t] = [m.dx / scale, m.dy / scale, m.dlog, m.dlog]
            sd = (config.flow_sd + m.fb) / scale
            q[t] = [sd**2, sd**2, config.flow_scale_sd**2, config.flow_scale_sd**2]
        else:
            sd = config.lost_sd * h / scale
            q[t] = [sd**2, sd**2, 0.05**2, 0.05**2]
    return u, q
