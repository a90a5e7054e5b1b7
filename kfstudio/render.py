"""A video with the skeleton drawn on it (``kfstudio render``, the studio's Files tab): what a
coach or a paper is shown. Joints and bones in the studio's colours (by provenance; a
matched joint yellow through orange to red as its confidence falls), the region of interest
and the frame number optional; the original frame rate and size."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from .io.video import VideoError, open_video, write_video
from .model import PROVENANCE, Track
from .studio.overlays import BONE, REGION_COLOURS, joint_colour


def draw_skeleton(image: np.ndarray, track: Track, t: int, *, region: bool = True,
                  frame_number: bool = True) -> np.ndarray:
    """Frame ``t`` of the track drawn on ``image`` (BGR, H x W x 3), a new array."""
    out = image.copy()
    h, w = out.shape[:2]
    scale = max(h, w) / 640
    joints = np.asarray(track.joints[t], np.float64)
    seen = (joints[:, 2] > 0) & np.isfinite(joints[:, :2]).all(axis=1)
    boxes = track.meta.get("boxes")
    if region and boxes is not None and t < len(boxes) and boxes[t] is not None:
        sources = track.meta.get("region_source") or []
        colour = REGION_COLOURS.get(sources[t] if t < len(sources) else "tracked",
                                    REGION_COLOURS["tracked"])
        x0, y0, x1, y1 = (int(round(v)) for v in boxes[t])
        cv2.rectangle(out, (x0, y0), (x1, y1), colour[::-1], max(1, round(2 * scale)))
    bone = max(1, round(2 * scale))
    for a, b in track.skeleton.edges:
        if seen[a] and seen[b]:
            cv2.line(out, _pt(joints[a]), _pt(joints[b]), BONE[::-1], bone, cv2.LINE_AA)
    radius = max(2, round(4 * scale))
    for j in np.flatnonzero(seen):
        prov = PROVENANCE[int(track.provenance[t, j])]
        colour = joint_colour(prov, float(joints[j, 3]))
        cv2.circle(out, _pt(joints[j]), radius + 1, (20, 20, 20), -1, cv2.LINE_AA)
        cv2.circle(out, _pt(joints[j]), radius, colour[::-1], -1, cv2.LINE_AA)
    if frame_number:
        cv2.putText(out, str(t), (round(8 * scale), round(24 * scale)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale, (255, 255, 255),
                    max(1, round(2 * scale)), cv2.LINE_AA)
    return out


def _pt(joint) -> tuple[int, int]:
    return int(round(joint[0])), int(round(joint[1]))


def render_track(video_path, track: Track, out, *, region: bool = True,
                 frame_number: bool = True,
                 progress: Callable[[int, int], None] | None = None) -> int:
    """Write ``out`` (mp4): every frame of the video with the track drawn; returns the frames
    written. The track must have the video's frame count (VideoError otherwise)."""
    with open_video(video_path) as video:
        if len(video) != track.n_frames:
            raise VideoError(f"{video_path} has {len(video)} frames, the track "
                             f"{track.n_frames}: not the track of this video")
        fps, size = video.fps, video.size
        frames = (draw_skeleton(img, track, t, region=region, frame_number=frame_number)
                  for t, img in enumerate(video))

        def counted():
            for t, frame in enumerate(frames):
                if progress:
                    progress(t + 1, track.n_frames)
                yield frame

        return write_video(out, counted(), fps, size)
