"""The timeline under the frame: one lane per key frame (the distance matrix, with names,
a frame axis and a colour scale), detections, key-frame and correction marks, a confidence
lane, and the distance curves as lines (each key frame's distance over its median, and the
stroke's score that detection reads, with the depth a minimum needs to count). Drawn into an
image from plain data, so it is tested without a browser; the studio shows it in the scene
under the frame (a click on it jumps to its frame) and draws the current-frame marker over
it. It shows a window of the video's frames (``TimelineData.window``): the studio's = and -
keys zoom it about the current frame, 0 shows every frame, and it pans to keep the current
frame in view.

Colour of a key frame's lane at frame t: the robust z of its distance curve,
(d - median) / (1.4826 MAD) over the video (``recognise.robust_z``), clipped to +/- 3: bright
where the frame is unusually close to that key frame, dark where it is not. The same scale
on every video and key frame, which raw distances are not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..track.recognise import robust_z

WIDTH = 1440  # px of the rendered timeline (the browser scales it to the frame's width;
# drawn wider than it is shown, the text stays sharp)
LABEL_W = 150  # name column, at least; as wide as the longest name needs, up to LABEL_MAX
LABEL_MAX = 360
SCALE_W = 80  # colour scales at the right
LANE_H = 16
GAP = 3
AXIS_H = 22
PLOT_H = 90  # the distance curves as lines
PLOT_TOP = 2.0  # the plot's y range: distance / median from 0 to this (clipped above)
STROKE = (250, 250, 250)  # the stroke's score, as detection reads it
Z_RANGE = 3.0
FONT = cv2.FONT_HERSHEY_SIMPLEX
BACKGROUND = (24, 24, 28)
TEXT = (235, 235, 235)
DIM = (150, 150, 150)
KEY_COLOURS = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
               (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212),
               (0, 128, 128), (220, 190, 255)]
MARK_KEYFRAME = (60, 230, 60)
MARK_CORRECTION = (70, 170, 255)
MARK_DETECTION = (255, 80, 80)
MARK_REFINED = (235, 235, 235)  # frames the full run has matched after a first pass
REFINED_H = 3  # px: the bar along the confidence lane's top


@dataclass
class TimelineData:
    """What the timeline shows. ``curves`` (N, K) distances (NaN: not computed yet);
    ``names`` (K,) key-frame names; ``keyframe_frames`` frames of this video that are key
    frames; ``corrections`` frames with corrected joints; ``detections`` [(frame, label,
    score or None)]; ``confidence`` (N,) mean joint confidence of the track, or None."""

    n_frames: int
    curves: np.ndarray
    names: list[str]
    keyframe_frames: list[int] = field(default_factory=list)
    corrections: list[int] = field(default_factory=list)
    detections: list[tuple[int, str, float | None]] = field(default_factory=list)
    confidence: np.ndarray | None = None
    # the frames shown, [start, stop) (None: all)
    window: tuple[int, int] | None = None
    # the stroke's score curve as detection reads it (N,), and how far a minimum must stand
    # out below its neighbouring ridges to count (the rule's depth), or None before a run
    stroke_score: np.ndarray | None = None
    depth: float | None = None
    # key frames whose curves the plot draws (indices into names; None: every one)
    plotted: list[int] | None = None
    # (N,) frames a first pass filled in and the full run has not matched yet (dimmed in
    # the confidence lane), or None
    filled: np.ndarray | None = None
    # (N,) frames the full run has matched since a first pass was shown (a bar along the top
    # of the confidence lane: the refinement's progress), or None
    refined: np.ndarray | None = None


@dataclass(frozen=True)
class Layout:
    """Where things are in the rendered image (pixels): the frames [start, stop) across the
    plot, the lanes, then the curves' plot (``plot_h`` high), then the frame axis."""

    n_frames: int
    n_lanes: int
    width: int = WIDTH
    start: int = 0
    stop: int | None = None
    label_w: int = LABEL_W
    plot_h: int = 0

    @property
    def shown(self) -> int:
        """How many frames the plot shows."""
        return max((self.n_frames if self.stop is None else self.stop) - self.start, 1)

    @property
    def x0(self) -> int:
        return self.label_w

    @property
    def x1(self) -> int:
        return self.width - SCALE_W

    @property
    def plot_top(self) -> int:
        return self.lane_top(self.n_lanes)

    @property
    def axis_y(self) -> int:
        """The frame axis' line: the current-frame marker stops here, above its numbers."""
        return self.plot_top + self.plot_h

    @property
    def height(self) -> int:
        return self.axis_y + AXIS_H

    def lane_top(self, i: int) -> int:
        return GAP + i * (LANE_H + GAP)

    def frame_x(self, t) -> np.ndarray:
        """Centre pixel column of frame t (outside [x0, x1) for a frame outside the window)."""
        span = self.x1 - self.x0
        return self.x0 + (np.asarray(t, float) - self.start + 0.5) * span / self.shown

    def frame_at(self, u: float) -> int | None:
        """The frame under pixel column u, or None outside the plot."""
        if not self.x0 <= u < self.x1:
            return None
        t = self.start + int((u - self.x0) * self.shown / (self.x1 - self.x0))
        return min(max(t, 0), self.n_frames - 1)

    def visible(self, t: int) -> bool:
        return self.start <= t < self.start + self.shown


def zoomed(window: tuple[int, int] | None, n_frames: int, centre: int,
           factor: float) -> tuple[int, int] | None:
    """The window ``factor`` times as wide (0.5: zoom in), about frame ``centre``, inside
    the video; None when it covers every frame. At least 20 frames stay in view."""
    start, stop = window or (0, n_frames)
    width = int(round(min(max((stop - start) * factor, min(20, n_frames)), n_frames)))
    if width >= n_frames:
        return None
    left = int(round(centre - (centre - start) * width / max(stop - start, 1)))
    left = min(max(left, 0), n_frames - width)
    return (left, left + width)


def following(window: tuple[int, int] | None, n_frames: int, t: int
              ) -> tuple[int, int] | None:
    """The window panned (its width kept) so that frame t is in view."""
    if window is None:
        return None
    start, stop = window
    width = stop - start
    if start <= t < stop:
        return window
    left = t - width // 2
    left = min(max(left, 0), n_frames - width)
    return (left, left + width)


def lanes_of(data: TimelineData) -> list[str]:
    """The lanes drawn, top to bottom."""
    return [f"key:{i}" for i in range(len(data.names))] + ["detections", "marks", "confidence"]


def layout_of(data: TimelineData) -> Layout:
    n = max(int(data.n_frames), 1)
    start, stop = data.window or (0, n)
    need = max((_width(name) for name in data.names), default=0) + 30
    label = int(min(max(LABEL_W, need), LABEL_MAX))
    has_plot = np.isfinite(np.asarray(data.curves, float)).sum() >= 3
    return Layout(n, len(lanes_of(data)), start=int(start), stop=int(stop), label_w=label,
                  plot_h=PLOT_H if has_plot else 0)


def _width(s: str, scale: float = 0.42) -> int:
    return cv2.getTextSize(s, FONT, scale, 1)[0][0]


def key_colour(i: int) -> tuple[int, int, int]:
    return KEY_COLOURS[i % len(KEY_COLOURS)]


def z_colours(z: np.ndarray) -> np.ndarray:
    """(N,) robust z -> (N, 3) uint8: z <= -3 bright yellow, 0 dim blue, >= +3 black;
    NaN (not computed) dark grey."""
    z = np.asarray(z, float)
    x = np.clip((Z_RANGE - np.nan_to_num(z, nan=Z_RANGE)) / (2 * Z_RANGE), 0, 1)  # 1 = good
    stops = np.array([[0, 0, 0], [30, 40, 110], [40, 150, 170], [255, 235, 60]], float)
    pos = x * (len(stops) - 1)
    lo = np.minimum(pos.astype(int), len(stops) - 2)
    f = (pos - lo)[:, None]
    rgb = stops[lo] * (1 - f) + stops[lo + 1] * f
    rgb[~np.isfinite(z)] = (55, 55, 60)
    return rgb.astype(np.uint8)


def confidence_colours(c: np.ndarray) -> np.ndarray:
    """(N,) confidence in [0, 1] -> red (0) .. amber (0.5) .. green (1); NaN grey."""
    c = np.asarray(c, float)
    x = np.clip(np.nan_to_num(c, nan=0.0), 0, 1)[:, None]
    low, mid, high = np.array([220, 40, 40.]), np.array([240, 180, 40.]), np.array([40, 200, 70.])
    rgb = np.where(x < 0.5, low + (mid - low) * (x / 0.5), mid + (high - mid) * ((x - 0.5) / 0.5))
    rgb[~np.isfinite(c)] = (55, 55, 60)
    return rgb.astype(np.uint8)


def _text(img, s: str, x: int, y: int, colour=TEXT, scale: float = 0.42) -> None:
    cv2.putText(img, s, (int(x), int(y)), FONT, scale, colour, 1, cv2.LINE_AA)


def _fit(s: str, width: int, scale: float = 0.42) -> str:
    """``s``, cut with a "~" where it would be wider than ``width`` px."""
    def size(x: str) -> int:
        return cv2.getTextSize(x, FONT, scale, 1)[0][0]

    if size(s) <= width:
        return s
    while s and size(s + "~") > width:
        s = s[:-1]
    return s + "~"


def _strip(img, top: int, lay: Layout, colours: np.ndarray, height: int = LANE_H) -> None:
    """Fill a lane (its top ``height`` rows) with one colour per frame (nearest frame per
    pixel column)."""
    cols = np.arange(lay.x0, lay.x1)
    t = np.minimum(lay.start + ((cols - lay.x0 + 0.5) * lay.shown
                                / (lay.x1 - lay.x0)).astype(int), lay.n_frames - 1)
    img[top : top + height, lay.x0 : lay.x1] = colours[t][None]


def _ticks(lay: Layout) -> np.ndarray:
    """Round frame numbers for the axis in the window, about 10 of them."""
    raw = max(lay.shown / 10, 1)
    step = min(m * 10**e for e in range(8) for m in (1, 2, 5) if m * 10**e >= raw)
    first = -(-lay.start // step) * step
    return np.arange(first, lay.start + lay.shown, step)


def _marks(img, top: int, lay: Layout, frames, colour, height: int = LANE_H) -> None:
    for f in frames:
        if 0 <= f < lay.n_frames and lay.visible(f):
            x = int(round(float(lay.frame_x(f))))
            cv2.line(img, (x, top), (x, top + height - 1), colour, 2)


def render(data: TimelineData) -> tuple[np.ndarray, Layout]:
    """(H, W, 3) uint8 RGB image of the timeline, and its layout."""
    lay = layout_of(data)
    img = np.empty((lay.height, lay.width, 3), np.uint8)
    img[:] = BACKGROUND
    curves = np.asarray(data.curves, float).reshape(lay.n_frames, -1)
    lane = 0
    for k, name in enumerate(data.names):
        top = lay.lane_top(lane)
        cv2.rectangle(img, (4, top + 3), (14, top + LANE_H - 4), key_colour(k), -1)
        _text(img, _fit(name, lay.x0 - 26), 20, top + LANE_H - 4)
        col = curves[:, k] if k < curves.shape[1] else np.full(lay.n_frames, np.nan)
        done = np.isfinite(col)
        z = np.full(lay.n_frames, np.nan)
        if done.sum() >= 3:
            z[done] = robust_z(col[done])
        _strip(img, top, lay, z_colours(z))
        lane += 1
    # detections: a red tick per detection, its label above when there is room
    top = lay.lane_top(lane)
    _text(img, "detections", 20, top + LANE_H - 4, DIM)
    img[top : top + LANE_H, lay.x0 : lay.x1] = (38, 38, 44)
    shown = sorted((d for d in data.detections if lay.visible(d[0])), key=lambda d: d[0])
    xs = [int(round(float(lay.frame_x(f)))) for f, _, _ in shown]
    for i, (f, label, _score) in enumerate(shown):
        _marks(img, top, lay, [f], MARK_DETECTION)
        # the label in the room up to the next detection (or the plot's end), cut to it
        room = (xs[i + 1] if i + 1 < len(shown) else lay.x1) - xs[i] - 8
        if room >= 24:
            _text(img, _fit(str(label), room, 0.36), xs[i] + 4, top + LANE_H - 4,
                  (255, 170, 170), 0.36)
    lane += 1
    # key frames (green) and corrected frames (blue)
    top = lay.lane_top(lane)
    _text(img, "key", 20, top + LANE_H - 4, MARK_KEYFRAME)
    _text(img, "/ corrected", 20 + cv2.getTextSize("key ", FONT, 0.42, 1)[0][0],
          top + LANE_H - 4, MARK_CORRECTION)
    img[top : top + LANE_H, lay.x0 : lay.x1] = (38, 38, 44)
    _marks(img, top, lay, data.corrections, MARK_CORRECTION, LANE_H)
    _marks(img, top, lay, data.keyframe_frames, MARK_KEYFRAME, LANE_H // 2)
    lane += 1
    top = lay.lane_top(lane)
    first = data.filled is not None and bool(np.any(data.filled))
    _text(img, "first pass" if first else "confidence", 20, top + LANE_H - 4, DIM)
    if data.confidence is not None:
        colours = confidence_colours(data.confidence)
        if first:  # filled in between the frames the first pass tracked: dimmed
            colours[data.filled] = (colours[data.filled] * 0.35).astype(colours.dtype)
        _strip(img, top, lay, colours)
        if data.refined is not None:  # the full run's progress over the first pass
            bar = np.where(np.asarray(data.refined, bool)[:, None], np.array(MARK_REFINED),
                           np.array((38, 38, 44))).astype(np.uint8)
            _strip(img, top, lay, bar, REFINED_H)
    else:
        img[top : top + LANE_H, lay.x0 : lay.x1] = (38, 38, 44)
        _text(img, "no track yet", lay.x0 + 6, top + LANE_H - 4, DIM, 0.36)
    if lay.plot_h:
        _plot(img, lay, data, curves)
    # frame axis
    y = lay.axis_y
    cv2.line(img, (lay.x0, y), (lay.x1 - 1, y), DIM, 1)
    for f in _ticks(lay):
        x = int(round(float(lay.frame_x(f))))
        cv2.line(img, (x, y), (x, y + 4), DIM, 1)
        _text(img, str(int(f)), x - 4 * len(str(int(f))) + 2, y + 16, DIM, 0.38)
    _text(img, "frame" if data.window is None else
          f"frames {lay.start}-{lay.start + lay.shown - 1} of {lay.n_frames}", 20, y + 16,
          DIM, 0.38)
    _scales(img, lay, len(data.names))
    return img, lay


def plot_y(lay: Layout, value) -> np.ndarray:
    """Pixel row of a value (distance / median) in the curves' plot."""
    v = np.clip(np.asarray(value, float), 0, PLOT_TOP)
    top, bottom = lay.plot_top + 4, lay.plot_top + lay.plot_h - 4
    return bottom - v / PLOT_TOP * (bottom - top)


def _plot(img, lay: Layout, data: TimelineData, curves: np.ndarray) -> None:
    """The distance curves as lines: each plotted key frame's distance over its median (1:
    as close as usual; a stroke's key frames dip together where it starts), the stroke's
    score as detection reads it (white), its detections (red dots) and, at the left, a bar
    as long as the depth a minimum of the score must have below its neighbouring ridges to
    count (the rule has no fixed threshold)."""
    top, h = lay.plot_top, lay.plot_h
    img[top : top + h, lay.x0 : lay.x1] = (32, 32, 38)
    for v in (0.5, 1.0, 1.5):
        y = int(round(float(plot_y(lay, v))))
        cv2.line(img, (lay.x0, y), (lay.x1 - 1, y), (60, 60, 70) if v != 1.0 else (90, 90, 100),
                 1)
        _text(img, f"{v:.1f}", lay.x0 - 26, y + 4, DIM, 0.34)
    _text(img, "distance", 20, top + 14, DIM, 0.38)
    _text(img, "/ median", 20, top + 28, DIM, 0.38)
    frames = np.arange(lay.start, lay.start + lay.shown)
    xs = lay.frame_x(frames)
    picked = range(curves.shape[1]) if data.plotted is None else data.plotted
    for k in picked:
        if k >= curves.shape[1]:
            continue
        col = curves[:, k]
        ok = np.isfinite(col)
        if ok.sum() < 3:
            continue
        med = float(np.median(col[ok]))
        rel = np.where(ok, col / med if med > 0 else col, np.nan)[frames]
        _polyline(img, xs, plot_y(lay, rel), key_colour(k), rel)
    if data.stroke_score is not None and len(data.stroke_score) == lay.n_frames:
        score = np.asarray(data.stroke_score, float)[frames]
        _polyline(img, xs, plot_y(lay, score), STROKE, score, 2)
        for f, _, _ in data.detections:
            if lay.visible(f) and np.isfinite(data.stroke_score[f]):
                c = (int(round(float(lay.frame_x(f)))),
                     int(round(float(plot_y(lay, data.stroke_score[f])))))
                cv2.circle(img, c, 4, MARK_DETECTION, -1, cv2.LINE_AA)
        if data.depth:
            y1 = int(round(float(plot_y(lay, 1.0))))
            y0 = int(round(float(plot_y(lay, 1.0 - data.depth))))
            cv2.line(img, (lay.x0 + 4, y0), (lay.x0 + 4, y1), STROKE, 3)
            _text(img, "depth to count", lay.x0 + 10, max(y0, top + 12), STROKE, 0.34)


def _polyline(img, xs, ys, colour, values, thickness: int = 1) -> None:
    """Line segments between consecutive finite values."""
    ok = np.isfinite(values) & np.isfinite(ys)
    pts = np.column_stack([xs, np.where(ok, ys, 0.0)]).round().astype(np.int32)
    runs = np.split(np.arange(len(values)), np.flatnonzero(np.diff(ok.astype(int))) + 1)
    for run in runs:
        if len(run) >= 2 and ok[run[0]]:
            cv2.polylines(img, [pts[run]], False, colour, thickness, cv2.LINE_AA)


def _scales(img, lay: Layout, n_keys: int) -> None:
    """The two colour scales in the right margin: match (robust z) and confidence."""
    x = lay.x1 + 10
    w = 14
    if n_keys:
        top, bottom = lay.lane_top(0), lay.lane_top(n_keys) - GAP
        bottom = max(bottom, top + 3 * LANE_H)
        z = np.linspace(-Z_RANGE, Z_RANGE, bottom - top)
        img[top:bottom, x : x + w] = z_colours(z)[:, None]
        _text(img, "match", x + w + 4, top + 9, TEXT, 0.34)
        _text(img, "z -3", x + w + 4, top + 21, DIM, 0.32)
        _text(img, "z +3", x + w + 4, bottom - 2, DIM, 0.32)
    top = lay.lane_top(lay.n_lanes - 1)
    c = np.linspace(1, 0, LANE_H)
    img[top : top + LANE_H, x : x + w] = confidence_colours(c)[:, None]
    _text(img, "1", x + w + 4, top + 8, DIM, 0.32)
    _text(img, "0", x + w + 4, top + LANE_H, DIM, 0.32)
