"""Track files (``.kft``): a zip with ``track.json`` (metadata) and ``arrays.npz``.

Spec: docs/track-format.md. Arrays are per frame, so 100k frames stay a few tens of MB and
load in one read; a frame's data is found by indexing, never by scanning.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from ..model import PROVENANCE, Skeleton, Track
from .atomic import atomic_path
from .header import check_header
from .library import skeleton_to_dict

FORMAT = "kfstudio-track"
FORMAT_VERSION = 1
ARRAYS = ("chosen", "distances", "joints", "provenance")


class TrackFormatError(ValueError):
    """A track file that is not valid."""


def write_track(path, track: Track) -> None:
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "fps": float(track.fps),
            "video": track.video, "n_frames": track.n_frames,
            "skeleton": skeleton_to_dict(track.skeleton),
            "keyframes": list(track.keyframe_names), "halves": list(track.halves),
            "provenance_codes": list(PROVENANCE), "meta": track.meta}
    buf = io.BytesIO()
    np.savez_compressed(buf, chosen=track.chosen.astype(np.int32),
                        distances=track.distances.astype(np.float32),
                        joints=track.joints.astype(np.float32),
                        provenance=track.provenance.astype(np.uint8))
    with atomic_path(path, suffix=".kft") as tmp, zipfile.ZipFile(tmp, "w") as zf:
        zf.writestr("track.json", json.dumps(meta, indent=1))
        zf.writestr("arrays.npz", buf.getvalue())


def read_track(path) -> Track:
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            meta = json.loads(zf.read("track.json"))
            arrays = np.load(io.BytesIO(zf.read("arrays.npz")), allow_pickle=False)
            data = {k: arrays[k] for k in ARRAYS}
    except FileNotFoundError:
        raise TrackFormatError(f"{path}: no such file") from None
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, ValueError) as exc:
        raise TrackFormatError(f"{path}: not a kfstudio track ({exc})") from None
    check_header(meta, FORMAT, FORMAT_VERSION, str(path), TrackFormatError)
    skeleton = Skeleton(**{k: tuple(tuple(e) if isinstance(e, list) else e for e in v)
                           for k, v in meta["skeleton"].items()})
    n = meta["n_frames"]
    shapes = {"chosen": (n, len(meta["halves"])), "distances": (n, len(meta["keyframes"])),
              "joints": (n, len(skeleton.joints), 4), "provenance": (n, len(skeleton.joints))}
    for k, shape in shapes.items():
        if data[k].shape != shape:
            raise TrackFormatError(f"{path}: {k} has shape {data[k].shape}, expected {shape}")
    return Track(skeleton, float(meta["fps"]), meta["video"], tuple(meta["keyframes"]),
                 tuple(meta["halves"]), data["chosen"], data["distances"], data["joints"],
                 data["provenance"], meta.get("meta", {}))
