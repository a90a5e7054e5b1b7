"""Ground-truth sequences: ``truth.json`` (format "kfstudio-truth") and ``masks.npz``.

Schema, version 1::

    {"format": "kfstudio-truth", "format_version": 1, "fps": 25.0, "width": W, "height": H,
     "n_frames": N, "joints": [names], "edges": [[i, j], ...],
     "frames": [{"joints": [[x, y, v], ...], "box": [x0, y0, x1, y1]}, ...],
     "events": [{"frame": f, "label": "forehand_start"}, ...],
     "source": {"kind": "synthetic" | "estimator", ...}}

``v`` follows COCO: 2 visible, 1 occluded, 0 not present. ``source.kind`` "estimator" marks
joints that came from a pose estimator (a reference, not ground truth).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import atomic_path, write_text_atomic
from .header import check_header

FORMAT = "kfstudio-truth"
FORMAT_VERSION = 1


class TruthFormatError(ValueError):
    """A truth file that is not valid; the message says where."""


@dataclass(frozen=True, eq=False)
class Truth:
    """Joints, boxes and events of a sequence.

    Attributes:
        joints: (N, J, 3) float64, x, y, v per frame and joint.
        boxes: (N, 4) float64, x0, y0, x1, y1 per frame.
    """

    fps: float
    width: int
    height: int
    joint_names: tuple[str, ...]
    edges: tuple[tuple[int, int], ...]
    joints: np.ndarray
    boxes: np.ndarray
    events: tuple[tuple[int, str], ...] = ()
    source: dict = field(default_factory=lambda: {"kind": "synthetic"})

    @property
    def n_frames(self) -> int:
        return len(self.joints)

    def event_frames(self, label: str) -> np.ndarray:
        return np.array([f for f, lab in self.events if lab == label], dtype=np.int64)


def truth_to_dict(truth: Truth) -> dict:
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "fps": float(truth.fps),
        "width": int(truth.width),
        "height": int(truth.height),
        "n_frames": truth.n_frames,
        "joints": list(truth.joint_names),
        "edges": [list(e) for e in truth.edges],
        "frames": [
            {"joints": [[round(float(x), 3), round(float(y), 3), int(v)] for x, y, v in fj],
             "box": [round(float(b), 3) for b in box]}
            for fj, box in zip(truth.joints, truth.boxes, strict=True)
        ],
        "events": [{"frame": int(f), "label": lab} for f, lab in truth.events],
        "source": truth.source,
    }


def write_truth(path, truth: Truth) -> None:
    write_text_atomic(path, json.dumps(truth_to_dict(truth), separators=(",", ":")))


def _need(cond: bool, path, message: str) -> None:
    if not cond:
        raise TruthFormatError(f"{path}: {message}")


def read_truth(path) -> Truth:
    """Read and validate a truth file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise TruthFormatError(f"{path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise TruthFormatError(f"{path}: not valid JSON ({exc})") from None
    check_header(doc, FORMAT, FORMAT_VERSION, str(path), TruthFormatError)
    for key in ("fps", "width", "height", "n_frames", "joints", "edges", "frames"):
        _need(key in doc, path, f'missing "{key}"')
    names = tuple(doc["joints"])
    frames = doc["frames"]
    _need(len(frames) == doc["n_frames"], path,
          f'"n_frames" is {doc["n_frames"]} but there are {len(frames)} frames')
    joints = np.zeros((len(frames), len(names), 3))
    boxes = np.zeros((len(frames), 4))
    for f, fr in enumerate(frames):
        arr = np.asarray(fr.get("joints"), dtype=np.float64)
        _need(arr.shape == (len(names), 3), path,
              f"frame {f}: joints must be {len(names)} x [x, y, v], got shape {arr.shape}")
        _need(bool(np.isin(arr[:, 2], (0, 1, 2)).all()), path, f"frame {f}: v must be 0, 1 or 2")
        joints[f] = arr
        box = np.asarray(fr.get("box"), dtype=np.float64)
        _need(box.shape == (4,), path, f"frame {f}: box must be [x0, y0, x1, y1]")
        boxes[f] = box
    edges = tuple(tuple(int(i) for i in e) for e in doc["edges"])
    _need(all(0 <= i < len(names) for e in edges for i in e), path, "edges refer to unknown joints")
    events = tuple((int(e["frame"]), str(e["label"])) for e in doc.get("events", []))
    _need(all(0 <= f < len(frames) for f, _ in events), path, "an event lies outside the frames")
    return Truth(float(doc["fps"]), int(doc["width"]), int(doc["height"]), names, edges, joints,
                 boxes, events, doc.get("source", {"kind": "synthetic"}))


def write_masks(path, masks: np.ndarray) -> None:
    """Silhouette masks (N, H, W) bool, bit-packed and compressed."""
    masks = np.asarray(masks, dtype=bool)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, packed=np.packbits(masks, axis=-1), shape=np.array(masks.shape))


def read_masks(path) -> np.ndarray:
    with np.load(path) as data:
        shape = tuple(int(s) for s in data["shape"])
        return np.unpackbits(data["packed"], axis=-1, count=shape[-1]).astype(bool).reshape(shape)
