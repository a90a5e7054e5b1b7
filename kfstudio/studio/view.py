"""Geometry of the studio's 2D view: image pixels <-> scene coordinates, and drawing helpers.

The frame lies in the plane z = 0 (1 scene unit = SCALE px, centred on the origin) and the
timeline (timeline.py) in a strip below it; the camera looks along +z from -z with a narrow field
of view, which is close to orthographic. Overlays sit at z = -0.01, nearer the camera.
"""

from __future__ import annotations

import numpy as np

SCALE = 100.0
Z_OVERLAY = -0.01
Z_JOINT = -0.02
FOV = 0.3
STRIP_GAP, STRIP_HEIGHT = 0.15, 1.2  # scene units below the image


class View:
    def __init__(self, width: int, height: int, n_frames: int):
        self.w, self.h, self.n = width, height, max(n_frames, 1)

    # -- image plane ---------------------------------------------------------------------------
    def to_world(self, uv, z: float = Z_OVERLAY) -> np.ndarray:
        uv = np.asarray(uv, dtype=np.float64)
        x = (uv[..., 0] - self.w / 2) / SCALE
        y = (uv[..., 1] - self.h / 2) / SCALE
        return np.stack([x, y, np.full_like(x, z)], axis=-1)

    def to_pixel(self, xyz) -> tuple[float, float]:
        return float(xyz[0] * SCALE + self.w / 2), float(xyz[1] * SCALE + self.h / 2)

    def ray_hit(self, origin, direction, z: float = 0.0):
        """Where a ray meets the plane z, in scene coordinates, or None."""
        o, d = np.asarray(origin, float), np.asarray(direction, float)
        if abs(d[2]) < 1e-12:
            return None
        t = (z - o[2]) / d[2]
        return None if t <= 0 else o + t * d

    def in_image(self, uv) -> bool:
        return 0 <= uv[0] < self.w and 0 <= uv[1] < self.h

    # -- timeline strip ------------------------------------------------------------------------
    def set_timeline(self, layout) -> None:
        """Place the rendered timeline (``timeline.Layout``) under the frame, as wide as it."""
        self.timeline = layout

    @property
    def strip_top(self) -> float:
        return self.h / 2 / SCALE + STRIP_GAP

    @property
    def strip_height(self) -> float:
        lay = getattr(self, "timeline", None)
        return STRIP_HEIGHT if lay is None else lay.height / lay.width * self.w / SCALE

    def _strip_u(self, x: float) -> float:
        """Timeline pixel column of scene x."""
        return (x / (self.w / SCALE) + 0.5) * self.timeline.width

    def frame_x(self, t) -> np.ndarray:
        """Scene x of frame t's column in the timeline."""
        lay = self.timeline
        return (lay.frame_x(t) / lay.width - 0.5) * self.w / SCALE

    def strip_frame(self, xyz) -> int | None:
        """The frame under a point of the timeline, or None outside its plot."""
        if getattr(self, "timeline", None) is None:
            return None
        if not self.strip_top <= xyz[1] <= self.strip_top + self.strip_height:
            return None
        return self.timeline.frame_at(self._strip_u(float(xyz[0])))

    def marker(self, t: int) -> np.ndarray:
        """The current-frame marker: a segment across the timeline's lanes and curves at
        frame t, ending at the frame axis (its numbers stay readable); none while frame t is
        outside the timeline's window."""
        lay = getattr(self, "timeline", None)
        if lay is not None and not lay.visible(t):
            return np.zeros((0, 2, 3), np.float32)
        x = float(self.frame_x(t))
        bottom = self.strip_height if lay is None else lay.axis_y / lay.height * self.strip_height
        return np.array([[[x, self.strip_top, Z_OVERLAY],
                          [x, self.strip_top + bottom, Z_OVERLAY]]], np.float32)

    def strip_centre(self) -> tuple[float, float, float]:
        return (0.0, self.strip_top + self.strip_height / 2, 0.0)

    def camera_pose(self, aspect: float | None = None,
                    free: float = 1.0) -> tuple[tuple, tuple]:
        """(position, look_at) that fit the image and the timeline into the part of a
        viewport of this ``aspect`` (width / height) left of the panel, a share ``free`` of
        its width (the content is centred there)."""
        top, bottom = -self.h / 2 / SCALE, self.strip_top + self.strip_height
        centre_y = 0.5 * (top + bottom)
        half_h = 0.5 * (bottom - top) * 1.06
        shift = 0.0
        if aspect:
            # the content's half width, in the viewport's vertical half-extents
            half_w = 0.5 * self.w / SCALE * 1.04
            half_h = max(half_h, half_w / (aspect * free))
            # centre the content in the free part: move the camera right (scene +x) by the
            # share of the viewport the panel covers
            shift = (1 - free) * half_h * aspect
        dist = half_h / np.tan(FOV / 2)
        return (shift, centre_y, -dist), (shift, centre_y, 0.0)


def polyline_segments(view: View, pts, closed: bool) -> np.ndarray:
    pts = np.asarray(pts, float).reshape(-1, 2)
    if len(pts) < 2:
        return np.zeros((0, 2, 3), np.float32)
    w = view.to_world(pts)
    seg = np.stack([w[:-1], w[1:]], axis=1)
    if closed:
        seg = np.concatenate([seg, np.stack([w[-1:], w[:1]], axis=1)])
    return seg.astype(np.float32)


def box_segments(view: View, box) -> np.ndarray:
    x0, y0, x1, y1 = box
    return polyline_segments(view, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)], True)


def skeleton_segments(view: View, joints: np.ndarray, edges) -> np.ndarray:
    seg = [(joints[a, :2], joints[b, :2]) for a, b in edges
           if joints[a, 2] > 0 and joints[b, 2] > 0]
    if not seg:
        return np.zeros((0, 2, 3), np.float32)
    return view.to_world(np.array(seg)).astype(np.float32)
