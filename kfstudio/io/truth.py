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

from . import safe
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
    """Read and validate a truth file; only TruthFormatError leaves this function."""
    path = Path(path)
    err = TruthFormatError
    doc = safe.read_json_file(path, err)
    check_header(doc, FORMAT, FORMAT_VERSION, str(path), err)
    for key in ("fps", "width", "height", "n_frames", "joints", "edges", "frames"):
        _need(key in doc, path, f'missing "{key}"')
    _need(isinstance(doc["joints"], list), path, '"joints" must be a list of names')
    names = tuple(safe.text(n, err, path, "a joint name") for n in doc["joints"])
    _need(len(set(names)) == len(names), path, "joint names must be unique")
    frames = doc["frames"]
    _need(isinstance(frames, list), path, '"frames" must be a list')
    n = safe.integer(doc["n_frames"], err, path, "n_frames", 0, safe.FRAMES_MAX)
    _need(len(frames) == n, path, f'"n_frames" is {n} but there are {len(frames)} frames')
    fps = safe.number(doc["fps"], err, path, "fps", 0.0, 10_000.0, open_lo=True)
    width = safe.integer(doc["width"], err, path, "width", 1, 100_000)
    height = safe.integer(doc["height"], err, path, "height", 1, 100_000)
    joints = np.zeros((len(frames), len(names), 3))
    boxes = np.zeros((len(frames), 4))
    for f, fr in enumerate(frames):
        where = f"{path}: frame {f}"
        _need(isinstance(fr, dict), path, f"frame {f}: not an object")
        arr = safe.finite_array(fr.get("joints"), err, where, "joints", tail=(3,))
        _need(arr.shape == (len(names), 3), path,
              f"frame {f}: joints must be {len(names)} x [x, y, v], got shape {arr.shape}")
        _need(bool(np.isin(arr[:, 2], (0, 1, 2)).all()), path, f"frame {f}: v must be 0, 1 or 2")
        joints[f] = arr
        _need(isinstance(fr.get("box"), list) and len(fr["box"]) == 4, path,
              f"frame {f}: box must be [x0, y0, x1, y1]")
        boxes[f] = [safe.number(v, err, where, "box", -safe.COORD_MAX, safe.COORD_MAX)
                    for v in fr["box"]]
    _need(isinstance(doc["edges"], list), path, '"edges" must be a list of joint pairs')
    edges = []
    for e in doc["edges"]:
        _need(isinstance(e, list) and len(e) == 2, path, "an edge must be a pair of joints")
        edges.append(tuple(safe.integer(i, err, path, "an edge's joint", 0, len(names) - 1)
                           for i in e))
    events = []
    raw_events = doc.get("events", [])
    _need(isinstance(raw_events, list), path, '"events" must be a list')
    for i, e in enumerate(raw_events):
        _need(isinstance(e, dict) and "frame" in e and "label" in e, path,
              f"event {i} must have a frame and a label")
        events.append((safe.integer(e["frame"], err, path, f"event {i}'s frame", 0,
                                    max(len(frames) - 1, 0)),
                       safe.text(e["label"], err, path, f"event {i}'s label")))
    _need(all(0 <= f < len(frames) for f, _ in events), path, "an event lies outside the frames")
    source = doc.get("source", {"kind": "synthetic"})
    _need(isinstance(source, dict), path, '"source" must be an object')
    return Truth(fps, width, height, names, tuple(edges), joints, boxes, tuple(events), source)


def write_masks(path, masks: np.ndarray) -> None:
    """Silhouette masks (N, H, W) bool, bit-packed and compressed."""
    masks = np.asarray(masks, dtype=bool)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, packed=np.packbits(masks, axis=-1), shape=np.array(masks.shape))


def read_masks(path) -> np.ndarray:
    """Masks written by write_masks; a damaged or oversized file is a TruthFormatError."""
    path = Path(path)
    err = TruthFormatError
    with safe.open_zip(path, err, path, "masks file (.npz)") as zf:
        shape = safe.parse_npy(safe.read_member(zf, "shape.npy", err, path, 4096), err, path,
                               "shape", kinds="iu", shape=(3,))
        n, h, w = (int(v) for v in shape)
        _need(0 <= n <= safe.FRAMES_MAX and 0 < h <= 100_000 and 0 < w <= 100_000, path,
              f"mask shape {shape.tolist()} is not (frames, height, width)")
        packed_shape = (n, h, (w + 7) // 8)
        raw = safe.read_member(zf, "packed.npy", err, path, n * h * ((w + 7) // 8) + 4096)
        packed = safe.parse_npy(raw, err, path, "packed", kinds="u", shape=packed_shape)
    return np.unpackbits(packed, axis=-1, count=w).astype(bool).reshape(n, h, w)
