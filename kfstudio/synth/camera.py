"""A virtual camera over an existing sequence: pan, zoom, shake and motion blur applied to
every frame, with the reference joints and boxes moved the same way.

This turns a fixed-camera clip with known joints (real pixels: the Pose2Sim clip; or a
render) into a panned one. The camera follows the person loosely, as an operator does:
its centre lags behind the person's (an exponential follow), swings about it by a slow
sinusoid of ``pan`` x the frame width, zooms between 1 and ``zoom`` and shakes by
``shake`` px per frame; each frame is blurred along the camera's own motion.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..io import Truth, open_video, read_truth, write_truth, write_video


@dataclass(frozen=True)
class CameraMotion:
    pan: float = 0.18  # swing of the view centre about the person, x the frame width
    zoom: float = 1.6  # the view zooms between 1 and this
    period: float = 3.0  # seconds of one swing
    follow: float = 0.15  # share of the gap to the person the camera closes per frame
    shake: float = 1.5  # px per frame
    blur: float = 0.6  # motion blur length, x the camera's motion per frame


def camera_path(truth: Truth, motion: CameraMotion, seed: int) -> np.ndarray:
    """(N, 2, 3) affine maps from the source frame to the output frame."""
    rng = np.random.default_rng(seed)
    n, w, h = truth.n_frames, truth.width, truth.height
    b = np.asarray(truth.boxes, np.float64)
    centre = np.column_stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2])
    centre = np.where(np.isfinite(centre), centre, [w / 2, h / 2])
    t = np.arange(n) / truth.fps
    phase = rng.uniform(0, 2 * np.pi, 2)
    zoom = 1 + (motion.zoom - 1) * (0.5 + 0.5 * np.sin(2 * np.pi * t / (1.7 * motion.period)
                                                       + phase[1]))
    view = np.empty((n, 2))
    view[0] = centre[0]
    for i in range(1, n):
        view[i] = view[i - 1] + motion.follow * (centre[i] - view[i - 1])
    view[:, 0] += motion.pan * w * np.sin(2 * np.pi * t / motion.period + phase[0])
    view += rng.normal(0, motion.shake, (n, 2))
    out = np.zeros((n, 2, 3))
    for i in range(n):
        # keep the view inside the source frame
        half_w, half_h = w / (2 * zoom[i]), h / (2 * zoom[i])
        cx = float(np.clip(view[i, 0], half_w, w - half_w))
        cy = float(np.clip(view[i, 1], half_h, h - half_h))
        out[i] = [[zoom[i], 0, w / 2 - zoom[i] * cx], [0, zoom[i], h / 2 - zoom[i] * cy]]
    return out


def _blurred(image: np.ndarray, shift: np.ndarray, length: float) -> np.ndarray:
    steps = int(np.ceil(np.hypot(*shift) * length))
    if steps < 2:
        return image
    k = np.zeros((2 * steps + 1, 2 * steps + 1), np.float32)
    d = shift / max(np.hypot(*shift), 1e-9)
    for s in np.linspace(-steps / 2, steps / 2, steps + 1):
        k[int(round(steps + s * d[1])), int(round(steps + s * d[0]))] = 1
    return cv2.filter2D(image, -1, k / k.sum())


def move_truth(truth: Truth, maps: np.ndarray) -> Truth:
    """The reference joints and boxes seen through the camera (joints leaving the frame
    become unseen)."""
    j = np.array(truth.joints, np.float64)
    xy = j[:, :, :2]
    j[:, :, :2] = np.einsum("nij,nkj->nki", maps[:, :, :2], xy) + maps[:, None, :, 2]
    outside = ((j[:, :, 0] < 0) | (j[:, :, 0] >= truth.width) | (j[:, :, 1] < 0)
               | (j[:, :, 1] >= truth.height))
    j[:, :, 2] = np.where(outside, 0, j[:, :, 2])
    b = np.array(truth.boxes, np.float64)
    z = maps[:, 0, 0]
    b = np.column_stack([z * b[:, 0] + maps[:, 0, 2], z * b[:, 1] + maps[:, 1, 2],
                         z * b[:, 2] + maps[:, 0, 2], z * b[:, 3] + maps[:, 1, 2]])
    return Truth(truth.fps, truth.width, truth.height, truth.joint_names, truth.edges, j, b,
                 truth.events, {**truth.source, "camera": "virtual pan, zoom, shake, blur"})


def pan_sequence(folder, out, *, seed: int = 0, motion: CameraMotion | None = None,
                 video_name: str = "video.mp4") -> Truth:
    """Write ``out``/video.mp4 and truth.json: the sequence in ``folder`` (its truth.json and
    ``video_name``) through a moving virtual camera."""
    motion = motion or CameraMotion()
    folder, out = Path(folder), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    truth = read_truth(folder / "truth.json")
    maps = camera_path(truth, motion, seed)
    with open_video(folder / video_name) as video:
        size, fps = video.size, video.fps
        if len(video) != truth.n_frames:
            raise ValueError(f"{folder}: {len(video)} frames but {truth.n_frames} in the truth")

        def frames():
            for i, image in enumerate(video):
                img = cv2.warpAffine(image, maps[i], size, flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_REFLECT)
                shift = maps[i, :, 2] - maps[i - 1, :, 2] if i else np.zeros(2)
                yield _blurred(img, shift, motion.blur)

        write_video(out / "video.mp4", frames(), fps, size)
    moved = move_truth(truth, maps)
    write_truth(out / "truth.json", moved)
    return moved
