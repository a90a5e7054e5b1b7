"""A sequence folder: ``video.mp4``, ``truth.json`` and ``masks.npz``."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .truth import Truth, write_masks, write_truth
from .video import write_video


def write_sequence(folder, frames: Iterable, *, fps: float, size: tuple[int, int],
                   joint_names, edges, events, source: dict) -> Truth:
    """Write rendered frames (objects with image, joints, box, mask) as a sequence folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    joints, boxes, masks = [], [], []

    def images():
        for fr in frames:
            joints.append(fr.joints)
            boxes.append(fr.box)
            masks.append(np.packbits(fr.mask, axis=-1))  # keep memory small while rendering
            yield fr.image

    write_video(folder / "video.mp4", images(), fps, size)
    unpacked = np.unpackbits(np.stack(masks), axis=-1, count=size[0]).astype(bool)
    write_masks(folder / "masks.npz", unpacked)
    truth = Truth(fps, size[0], size[1], tuple(joint_names), tuple(map(tuple, edges)),
                  np.stack(joints), np.asarray(boxes, dtype=np.float64), tuple(events), source)
    write_truth(folder / "truth.json", truth)
    return truth
