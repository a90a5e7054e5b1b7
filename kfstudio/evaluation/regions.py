"""The region of interest on real pixels with a moving camera: Weizmann frames (fixed
camera, silhouette masks) seen through the virtual camera (pan, zoom, shake, blur), the true
region from the moved mask boxes. Two settings: anchored at four frames (as own key frames
would), and from the person finder alone (as a library from another video)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..io import Truth, open_video, write_truth, write_video
from ..io.shared import read_weizmann_masks, weizmann_frames_dir
from ..model import Skeleton
from ..synth.camera import pan_sequence
from ..track.region import RegionConfig, box_iou, clip_boxes, follow_regions, person_to_region

SEQUENCES = {"quick": ("eli_jack",), "full": ("eli_jack", "ido_walk", "lyova_walk")}
ANCHORS = 4


def _mask_boxes(masks: np.ndarray) -> np.ndarray:
    out = np.zeros((len(masks), 4))
    for t, m in enumerate(masks):
        ys, xs = np.nonzero(m)
        if len(xs):
            out[t] = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
    return out


def _sequence(name: str, work: Path, seed: int) -> tuple[Path, Truth]:
    masks = read_weizmann_masks(name)
    folder = work / name
    folder.mkdir(parents=True, exist_ok=True)
    with open_video(weizmann_frames_dir(name)) as video:
        n = min(len(video), len(masks))
        fps, size = video.fps, video.size
        write_video(folder / "video.mp4", (video[t] for t in range(n)), fps, size)
    sk = Skeleton.person()
    truth = Truth(fps, size[0], size[1], sk.joints, sk.edges, np.zeros((n, 14, 3)),
                  _mask_boxes(masks[:n]), (), {"kind": "masks", "sequence": name})
    write_truth(folder / "truth.json", truth)
    moved = pan_sequence(folder, work / f"{name}_pan", seed=seed)
    return work / f"{name}_pan" / "video.mp4", moved


def weizmann_region_figures(quick: bool, log=print) -> dict:
    """Per sequence and setting: mean IoU of the region with the true one and the share of
    frames at IoU >= 0.7."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="kfstudio-regions-") as tmp:
        for i, name in enumerate(SEQUENCES["quick" if quick else "full"]):
            video, truth = _sequence(name, Path(tmp), seed=10 + i)
            seen = (truth.boxes[:, 2] > truth.boxes[:, 0])
            ref = clip_boxes(person_to_region(np.where(seen[:, None], truth.boxes,
                                                       [0, 0, 1, 1])), (truth.width,
                                                                        truth.height))
            n = truth.n_frames
            keys = [int(round(f * (n - 1))) for f in np.linspace(0, 1, ANCHORS)]
            keys = [k for k in keys if seen[k]]
            rows = {}
            for setting, anchors in (("anchored at 4 frames", keys), ("person finder", [])):
                with open_video(video) as v:
                    try:
                        r = follow_regions(iter(v), v.size,
                                           {k: (ref[k], "keyframe") for k in anchors},
                                           config=RegionConfig())
                    except ValueError as exc:  # nothing found the person
                        rows[setting] = {"failed": str(exc)}
                        continue
                scored = seen & ~np.isin(np.arange(n), anchors)
                iou = box_iou(r.boxes[scored], ref[scored])
                rows[setting] = {"iou_mean": round(float(iou.mean()), 3),
                                 "iou_share_07": round(float((iou >= 0.7).mean()), 3),
                                 "frames": int(scored.sum())}
            out[name] = rows
            log(f"  regions on panned {name} done")
    return out
