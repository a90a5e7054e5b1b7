"""On-disk cache of per-video results, so a re-run recomputes only what changed.

Layout: ``<cache dir>/<video key>/`` holds ``boxes-<hash>.npy`` (localisation) and
``kf-<hash>.npz`` (one key frame against every frame: distances, own costs, joints, and the
regions the frames were matched in). The
video key covers the path, size and modification time; a key frame's hash covers its
content and the matcher's options, so editing one key frame invalidates only its file.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np

from ..model import Keyframe
from .atomic import write_bytes_atomic


def digest(*parts) -> str:
    h = hashlib.sha1()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p).tobytes())
            h.update(str(p.shape).encode())
        else:
            h.update(repr(p).encode())
    return h.hexdigest()[:20]


def keyframe_digest(k: Keyframe, options) -> str:
    return digest(k.half, k.step, k.box, k.edges.points, k.edges.angles, k.joints,
                  *k.support, repr(options))


def video_key(path) -> str:
    p = Path(path).resolve()
    st = p.stat()
    return f"{p.stem}-{digest(str(p), st.st_size, st.st_mtime_ns)}"


class ResultCache:
    def __init__(self, root, video_path):
        self.dir = Path(root) / video_key(video_path)
        self.dir.mkdir(parents=True, exist_ok=True)

    def _save(self, name: str, **arrays) -> None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        write_bytes_atomic(self.dir / name, buf.getvalue())

    def load_array(self, kind: str, key: str) -> np.ndarray | None:
        """A per-frame array (boxes, quadrangles) saved under ``kind`` and ``key``."""
        p = self.dir / f"{kind}-{key}.npz"
        if not p.exists():
            return None
        with np.load(p) as d:
            return d["array"]

    def save_array(self, kind: str, key: str, array: np.ndarray) -> None:
        self._save(f"{kind}-{key}.npz", array=array)

    def load_keyframe(self, key: str, n_frames: int):
        p = self.dir / f"kf-{key}.npz"
        if not p.exists():
            return None
        with np.load(p) as d:
            if len(d["distances"]) != n_frames or "boxes" not in d:
                return None
            quads = d["quads"] if d["quads"].size else None
            return (d["distances"], d["own_costs"], d["joints"], d["n_edges"], d["boxes"],
                    quads)

    def save_keyframe(self, key: str, distances, own_costs, joints, n_edges, boxes,
                      quads=None) -> None:
        """One key frame against every frame, with the regions (and quadrangles) each frame
        was matched in: a later run recomputes only the frames whose region moved."""
        self._save(f"kf-{key}.npz", distances=distances, own_costs=own_costs, joints=joints,
                   n_edges=n_edges, boxes=boxes,
                   quads=np.zeros(0) if quads is None else quads)
