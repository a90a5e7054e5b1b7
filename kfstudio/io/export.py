"""Track exports: COCO keypoints (JSON), CVAT for video 1.1 (XML), CSV and DeepLabCut's
CSV layout (``poses.track_to_dlc``)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from ..model import PROVENANCE, Track
from .atomic import write_text_atomic

FORMATS = ("coco", "cvat", "csv", "dlc", "slp", "nwb", "labelstudio")  # the last by sleap-io
CATEGORY = "person"


def _coco_v(joint) -> int:
    """COCO visibility: 0 not labelled, 1 labelled but not visible, 2 visible."""
    x, y, vis, conf = joint
    if vis <= 0 and conf <= 0 and x == 0 and y == 0:
        return 0
    return 2 if vis > 0 else 1


def _box(joints: np.ndarray) -> list[float]:
    seen = joints[[_coco_v(j) > 0 for j in joints], :2]
    if not len(seen):
        return [0.0, 0.0, 0.0, 0.0]
    lo, hi = seen.min(axis=0), seen.max(axis=0)
    return [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])]


def write_frames(video_path, folder, pattern: str, n_frames: int) -> int:
    """The video's frames as images named ``pattern`` in ``folder`` (made if needed)."""
    import cv2

    from .video import VideoError, open_video

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open_video(video_path) as video:
        if len(video) != n_frames:
            raise VideoError(f"{video_path} has {len(video)} frames, the track {n_frames}")
        for t, image in enumerate(video):
            if not cv2.imwrite(str(folder / pattern.format(t)), image,
                               [cv2.IMWRITE_JPEG_QUALITY, 95]):
                raise OSError(f"cannot write {folder / pattern.format(t)}")
    return n_frames


def track_to_coco(track: Track, width: int, height: int, file_pattern: str = "frame_{:06d}.png"):
    """COCO keypoints: one image per frame (with a 0-based ``frame_index``), one annotation per
    frame with a person; ``attributes.track_id`` carries identity, as CVAT does."""
    sk = track.skeleton
    images, annotations = [], []
    for t in range(track.n_frames):
        images.append({"id": t + 1, "width": int(width), "height": int(height),
                       "file_name": file_pattern.format(t), "frame_index": t, "license": 0,
                       "flickr_url": "", "coco_url": "", "date_captured": 0})
        joints = track.joints[t]
        vis = [_coco_v(j) for j in joints]
        if not any(vis):
            continue
        kps = []
        for j, v in zip(joints, vis, strict=True):
            kps += [float(j[0]), float(j[1]), v] if v else [0.0, 0.0, 0]
        bbox = _box(joints)
        conf = joints[:, 3]
        annotations.append({
            "id": len(annotations) + 1, "image_id": t + 1, "category_id": 1,
            "segmentation": [], "area": bbox[2] * bbox[3], "bbox": bbox, "iscrowd": 0,
            "keypoints": kps, "num_keypoints": int(sum(v > 0 for v in vis)),
            "score": float(conf[np.array(vis) > 0].mean()) if any(vis) else 0.0,
            "attributes": {"track_id": 1, "keyframe": bool(
                (track.provenance[t] == PROVENANCE.index("keyframe")).any()),
                "confidence": [round(float(c), 4) for c in conf]},
        })
    categories = [{"id": 1, "name": CATEGORY, "supercategory": CATEGORY,
                   "keypoints": list(sk.joints),
                   "skeleton": [[i + 1, j + 1] for i, j in sk.edges]}]
    return {"info": {"description": f"kfstudio track of {track.video}", "version": "1.0",
                     "year": 2026, "contributor": "kfstudio", "date_created": ""},
            "licenses": [{"id": 0, "name": "", "url": ""}], "images": images,
            "annotations": annotations, "categories": categories}


def track_to_cvat(track: Track, width: int, height: int) -> str:
    """CVAT for video 1.1: one skeleton track; key frames keyframe=1, matched frames 0."""
    sk = track.skeleton
    root = ET.Element("annotations")
    ET.SubElement(root, "version").text = "1.1"
    meta = ET.SubElement(root, "meta")
    task = ET.SubElement(meta, "task")
    ET.SubElement(task, "name").text = track.video
    ET.SubElement(task, "size").text = str(track.n_frames)
    ET.SubElement(task, "mode").text = "interpolation"
    ET.SubElement(task, "start_frame").text = "0"
    ET.SubElement(task, "stop_frame").text = str(max(track.n_frames - 1, 0))
    labels = ET.SubElement(task, "labels")
    label = ET.SubElement(labels, "label")
    ET.SubElement(label, "name").text = CATEGORY
    ET.SubElement(label, "type").text = "skeleton"
    svg = []
    for i, name in enumerate(sk.joints):
        svg.append(f'<circle r="1.5" cx="{i}" cy="0" data-type="element node" '
                   f'data-element-id="{i + 1}" data-node-id="{i + 1}" data-label-name="{name}">'
                   "</circle>")
    for i, j in sk.edges:
        svg.append(f'<line x1="{i}" y1="0" x2="{j}" y2="0" data-type="edge" '
                   f'data-node-from="{i + 1}" data-node-to="{j + 1}"></line>')
    ET.SubElement(label, "svg").text = "".join(svg)
    ET.SubElement(label, "attributes")
    for name in sk.joints:
        child = ET.SubElement(labels, "label")
        ET.SubElement(child, "name").text = name
        ET.SubElement(child, "type").text = "points"
        ET.SubElement(child, "parent").text = CATEGORY
        ET.SubElement(child, "attributes")
    size = ET.SubElement(task, "original_size")
    ET.SubElement(size, "width").text = str(int(width))
    ET.SubElement(size, "height").text = str(int(height))
    tr = ET.SubElement(root, "track", id="0", label=CATEGORY, source="auto")
    key = PROVENANCE.index("keyframe")
    user = PROVENANCE.index("user")
    for t in range(track.n_frames):
        prov = track.provenance[t]
        frame_key = int(bool(((prov == key) | (prov == user)).any()))
        skel = ET.SubElement(tr, "skeleton", frame=str(t), keyframe=str(frame_key), outside="0",
                             occluded="0", z_order="0")
        for j, name in enumerate(sk.joints):
            x, y, vis, _ = track.joints[t, j]
            absent = prov[j] == 0
            ET.SubElement(skel, "points", label=name, outside=str(int(absent)),
                          occluded=str(int(vis <= 0 and not absent)),
                          keyframe=str(int(prov[j] in (key, user))),
                          points=f"{x:.2f},{y:.2f}")
    ET.indent(root)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode")


def track_to_csv(track: Track) -> str:
    """frame, joint, x, y, visible, confidence, source: one row per frame and joint."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["frame", "joint", "x", "y", "visible", "confidence", "source"])
    for t in range(track.n_frames):
        for j, name in enumerate(track.skeleton.joints):
            x, y, vis, conf = track.joints[t, j]
            w.writerow([t, name, f"{x:.3f}", f"{y:.3f}", int(vis > 0), f"{conf:.4f}",
                        PROVENANCE[int(track.provenance[t, j])]])
    return out.getvalue()


FRAME_PATTERN = "frame_{:06d}.jpg"  # the frames written beside a COCO export when asked


def export_track(track: Track, fmt: str, path, width: int, height: int,
                 frames_dir=None, video=None) -> None:
    """Write ``track`` as ``fmt``. With ``frames_dir`` (COCO only) the video's frames are
    written there as the images the JSON names, so that readers that open the images
    (sleap-io's ``load_coco(path, dataset_root=frames_dir)``, pycocotools' tools) find
    every frame."""
    if frames_dir is not None and fmt != "coco":
        raise ValueError("the frames are written beside a COCO export only (--format coco)")
    if fmt in ("slp", "nwb", "labelstudio"):
        from .sleap import write_labels

        write_labels(track, fmt, path)
        return
    if fmt == "coco":
        pattern = FRAME_PATTERN if frames_dir is not None else "frame_{:06d}.png"
        text = json.dumps(track_to_coco(track, width, height, pattern))
        if frames_dir is not None:
            write_frames(video or track.video, frames_dir, pattern, track.n_frames)
    elif fmt == "cvat":
        text = track_to_cvat(track, width, height)
    elif fmt == "csv":
        text = track_to_csv(track)
    elif fmt == "dlc":
        from .poses import track_to_dlc

        text = track_to_dlc(track)
    else:
        raise ValueError(f"unknown export format {fmt!r}; choose from {FORMATS}")
    write_text_atomic(path, text)
