"""Track files (``.kft``): a zip with ``track.json`` (metadata) and ``arrays.npz``.

Spec: docs/track-format.md. Arrays are per frame, so 100k frames stay a few tens of MB and
load in one read; a frame's data is found by indexing, never by scanning.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from pathlib import Path

import numpy as np

from ..model import PROVENANCE, Track
from . import safe
from .atomic import atomic_path
from .header import check_header
from .library import skeleton_from_dict, skeleton_to_dict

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
    """Read and validate a track; only TrackFormatError leaves this function (sizes capped
    before inflating, array shapes checked against the metadata before any is allocated)."""
    path = Path(path)
    err = TrackFormatError
    with safe.open_zip(path, err, path, "kfstudio track (not a zip file)") as zf:
        meta = safe.parse_json(safe.read_member(zf, "track.json", err, path, safe.JSON_MAX),
                               err, f"{path}: track.json", constants=True)
        check_header(meta, FORMAT, FORMAT_VERSION, str(path), err)
        for key in ("fps", "video", "n_frames", "skeleton", "keyframes", "halves"):
            if key not in meta:
                safe.fail(err, path, f'track.json: missing "{key}"')
        skeleton = skeleton_from_dict(meta["skeleton"], err, f"{path}: track.json")
        n = safe.integer(meta["n_frames"], err, path, "n_frames", 0, safe.FRAMES_MAX)
        if n * max(len(skeleton.joints), 1) > safe.cells_max():
            raise err(f"{path}: declares {n:,} frames of {len(skeleton.joints)} joints, more "
                      f"than the {safe.cells_max():,} frame joints allowed (set "
                      "KFSTUDIO_MAX_CELLS to raise the limit)")
        fps = safe.number(meta["fps"], err, path, "fps", 0.0, 10_000.0, open_lo=True)
        names = _strings(meta["keyframes"], path, "keyframes")
        halves = _strings(meta["halves"], path, "halves")
        video = safe.text(meta["video"], err, path, "video", empty=True)
        extra = meta.get("meta", {})
        if not isinstance(extra, dict):
            safe.fail(err, path, '"meta" must be an object')
        j = len(skeleton.joints)
        expected = {"chosen": {"shape": (n, len(halves)), "dtype": np.int32, "kinds": "i"},
                    "distances": {"shape": (n, len(names)), "dtype": np.float32, "kinds": "f"},
                    "joints": {"shape": (n, j, 4), "dtype": np.float32, "kinds": "f"},
                    "provenance": {"shape": (n, j), "dtype": np.uint8, "kinds": "u"}}
        cap = sum(math.prod(e["shape"]) * np.dtype(e["dtype"]).itemsize
                  for e in expected.values())
        raw = safe.read_member(zf, "arrays.npz", err, path, cap + cap // 50 + (1 << 16))
    data = safe.read_npz(raw, err, f"{path}: arrays.npz", expected)
    if not np.isfinite(data["joints"]).all():
        safe.fail(err, path, "joints hold a value that is not finite (NaN or inf)")
    if len(names) and data["chosen"].size and not (
            (data["chosen"] >= -1) & (data["chosen"] < len(names))).all():
        safe.fail(err, path, "chosen names a key frame that is not in the track")
    if data["provenance"].size and data["provenance"].max() >= len(PROVENANCE):
        safe.fail(err, path, f"provenance codes must be below {len(PROVENANCE)}")
    return Track(skeleton, fps, video, names, halves, data["chosen"], data["distances"],
                 data["joints"], data["provenance"], extra)


def _strings(value, path, field: str) -> tuple[str, ...]:
    if not isinstance(value, list):
        safe.fail(TrackFormatError, path, f'"{field}" must be a list of names')
    return tuple(safe.text(v, TrackFormatError, path, f"a name in {field}") for v in value)
