"""Key-frame libraries: one ``.kfl`` file, a zip (spec: docs/library-format.md)."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import cv2
import numpy as np

from ..model import EdgeSet, Keyframe, Library, Skeleton
from . import safe
from .atomic import atomic_path
from .header import check_header
from .safe import read_member

FORMAT = "kfstudio-library"
FORMAT_VERSION = 1


class LibraryFormatError(ValueError):
    """A library file that is not valid; the message says what is wrong and where."""


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def skeleton_to_dict(s: Skeleton) -> dict:
    return {"joints": list(s.joints), "edges": [list(e) for e in s.edges],
            "parents": list(s.parents), "upper": list(s.upper), "lower": list(s.lower),
            "mirror": list(s.mirror)}


def write_library(path, library: Library) -> None:
    """Write atomically (temp file in the same folder, fsync, replace)."""
    entries = []
    with atomic_path(path, suffix=".kfl") as tmp, zipfile.ZipFile(
            tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for i, k in enumerate(library.keyframes):
            base = f"keyframes/{i:03d}"
            files = {"edges_points": f"{base}/edges_points.npy",
                     "edges_angles": f"{base}/edges_angles.npy",
                     "support": f"{base}/support.json"}
            zf.writestr(files["edges_points"], _npy(k.edges.points))
            zf.writestr(files["edges_angles"], _npy(k.edges.angles))
            zf.writestr(files["support"], json.dumps([s.tolist() for s in k.support]))
            if k.crop is not None:
                files["crop"] = f"{base}/crop.png"
                ok, png = cv2.imencode(".png", k.crop)
                if not ok:
                    raise ValueError(f"key frame {k.name!r}: its crop cannot be encoded as PNG")
                zf.writestr(files["crop"], png.tobytes())
            if k.patches is not None:
                files["patches"] = f"{base}/patches.npy"
                zf.writestr(files["patches"], _npy(k.patches.astype(np.uint8)))
            entries.append({
                "name": k.name, "half": k.half, "source": k.source, "frame": int(k.frame),
                "box": [float(v) for v in k.box], "mirrored": bool(k.mirrored),
                "step": int(k.step),
                "joints": k.joints.tolist(),
                "silhouettes": [np.asarray(s).tolist() for s in k.silhouettes],
                "files": files,
            })
        manifest = {"format": FORMAT, "format_version": FORMAT_VERSION,
                    "skeleton": skeleton_to_dict(library.skeleton), "keyframes": entries,
                    "settings": library_settings(library)}
        zf.writestr("manifest.json", json.dumps(manifest, indent=1))


def _fail(path, message: str):
    raise LibraryFormatError(f"{path}: {message}")


STEP_MAX = 64       # px between sampled edge points
EDGES_MAX = 1_000_000  # edge points of one key frame


def skeleton_from_dict(doc, error: type[Exception], where) -> Skeleton:
    """A Skeleton from its JSON form (the libraries' and tracks' "skeleton")."""
    if not isinstance(doc, dict):
        safe.fail(error, where, "bad skeleton (not an object)")
    fields = ("joints", "edges", "parents", "upper", "lower", "mirror")
    missing = [f for f in fields if f not in doc]
    if missing:
        safe.fail(error, where, f"bad skeleton (missing {missing})")
    at = f"{where}: bad skeleton"
    try:
        joints = tuple(safe.text(j, error, at, "a joint name") for j in _list(doc["joints"]))
        n = len(joints)
        ints = {f: tuple(safe.integer(v, error, at, f, -1, max(n, 1))
                         for v in _list(doc[f])) for f in ("parents", "upper", "lower", "mirror")}
        edges = tuple(tuple(safe.integer(v, error, at, "edges", 0, max(n, 1))
                            for v in _list(e)) for e in _list(doc["edges"]))
        if any(len(e) != 2 for e in edges):
            raise ValueError("every edge joins two joints")
        if any(not -1 <= p < n for p in ints["parents"]) or any(
                not 0 <= m < n for m in ints["mirror"]):
            raise ValueError("parents and mirror must name joints")
        return Skeleton(joints, edges, **ints)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, error):
            raise
        safe.fail(error, where, f"bad skeleton ({exc})")


def _list(value) -> list:
    if not isinstance(value, list):
        raise TypeError(f"expected a list, got {type(value).__name__}")
    return value


def read_library(path) -> Library:
    """Read and validate a library; every problem is reported with its place in the file.

    Only LibraryFormatError leaves this function: sizes are capped before anything is
    inflated (kfstudio.io.safe), values are checked (finite joints and boxes, frames and
    steps in range), and a damaged archive says which member is corrupt."""
    path = Path(path)
    with safe.open_zip(path, LibraryFormatError, path, "kfstudio library (not a zip file)"
                       ) as zf:
        raw = read_member(zf, "manifest.json", LibraryFormatError, path, safe.JSON_MAX)
        manifest = safe.parse_json(raw, LibraryFormatError, f"{path}: manifest.json")
        check_header(manifest, FORMAT, FORMAT_VERSION, f"{path}: manifest.json",
                     LibraryFormatError)
        skeleton = skeleton_from_dict(manifest.get("skeleton"), LibraryFormatError,
                                      f"{path}: manifest.json")
        entries = manifest.get("keyframes", [])
        if not isinstance(entries, list):
            _fail(path, 'manifest.json: "keyframes" must be a list')
        keyframes = [_read_keyframe(zf, path, i, entry, skeleton)
                     for i, entry in enumerate(entries)]
        settings = settings_from_doc(manifest.get("settings"), LibraryFormatError,
                                     f"{path}: manifest.json")
    try:
        return Library(skeleton, tuple(keyframes), settings)
    except ValueError as exc:
        _fail(path, str(exc))


def library_settings(library: Library) -> dict:
    """The settings a library is written with: its fixed ones, and for a half without them
    what its key frames derive now (``track.pipeline.half_settings``), so that key frames
    added to it later (the studio, another library) change no other key frame's matches."""
    from ..track.pipeline import half_settings

    return {**half_settings(library.keyframes), **(library.settings or {})}


def settings_from_doc(doc, err, at: str) -> dict | None:
    """Validated ``{"upper": {"step": int, "height": float or null}, ...}`` (None: absent,
    as in libraries written before the settings were kept)."""
    if doc is None:
        return None
    if not isinstance(doc, dict):
        safe.fail(err, at, '"settings" must be an object')
    out = {}
    for half, v in doc.items():
        where = f"{at}: settings of {half!r}"
        if half not in ("upper", "lower", "whole") or not isinstance(v, dict):
            safe.fail(err, at, f'"settings" maps upper, lower or whole to an object, got '
                               f"{half!r}")
        height = v.get("height")
        if height is not None:
            height = safe.number(height, err, where, "height", 1e-3, 1e6)
        out[half] = {"step": safe.integer(v.get("step"), err, where, "step", 1, STEP_MAX),
                     "height": height}
    return out


def _member(zf, path, where, name):
    if not isinstance(name, str):
        _fail(path, f"{where}: a member name must be a string, got {name!r}")
    return read_member(zf, name, LibraryFormatError, f"{path}: {where}")


def _array(zf, path, where, name, **checks):
    if not isinstance(name, str):
        _fail(path, f"{where}: a member name must be a string, got {name!r}")
    data = read_member(zf, name, LibraryFormatError, f"{path}: {where}", safe.ARRAY_MAX)
    return safe.parse_npy(data, LibraryFormatError, f"{path}: {where}", name, **checks)


def _png(data: bytes, path, where, name) -> np.ndarray:
    """Decode a PNG after reading its declared size from the header (no PNG bomb)."""
    if len(data) < 24 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        _fail(path, f"{where}: {name} is not a PNG image")
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if w * h > safe.PIXELS_MAX:
        _fail(path, f"{where}: {name} declares {w}x{h} pixels, more than allowed")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        _fail(path, f"{where}: {name} is not a PNG image (corrupt)")
    return img


def _read_keyframe(zf, path, i: int, e, skeleton: Skeleton) -> Keyframe:
    if not isinstance(e, dict):
        _fail(path, f"key frame {i}: not an object")
    name = e.get("name", "?")
    where = f"key frame {i} ({name!r})" if isinstance(name, str) else f"key frame {i}"
    at = f"{path}: {where}"
    err = LibraryFormatError
    n_joints = len(skeleton.joints)
    try:
        files = e["files"]
        if not isinstance(files, dict):
            _fail(path, f'{where}: "files" must be an object')
        points = _array(zf, path, where, files["edges_points"], kinds="iuf", ndim=2,
                        tail=(2,))
        angles = _array(zf, path, where, files["edges_angles"], kinds="iuf", ndim=1)
        if len(points) > EDGES_MAX:
            _fail(path, f"{where}: {len(points)} edge points, more than {EDGES_MAX}")
        edges = EdgeSet(points, angles)
        support_doc = safe.parse_json(_member(zf, path, where, files["support"]), err,
                                      f"{at}: {files['support']}", expect=list)
        support = tuple(np.asarray([safe.integer(v, err, at, "support", 0, len(edges))
                                    for v in _list(s)], dtype=np.int64).reshape(-1)
                        for s in support_doc)
        crop = _png(_member(zf, path, where, files["crop"]), path, where, files["crop"]) \
            if "crop" in files else None
        patches = None
        if "patches" in files:
            patches = _array(zf, path, where, files["patches"], kinds="u", ndim=4)
            if len(patches) != n_joints or patches.shape[-1] != 3:
                _fail(path, f"{where}: patches have shape {patches.shape}, expected "
                            f"({n_joints}, L, L, 3)")
        joints = safe.finite_array(e["joints"], err, at, "joints", tail=(3,))
        if len(joints) != n_joints:
            _fail(path, f"{where}: {len(joints)} joints, the skeleton has {n_joints}")
        silhouettes = tuple(safe.finite_array(s, err, at, "a silhouette", tail=(2,))
                            for s in _list(e.get("silhouettes", [])))
        return Keyframe(
            name=safe.text(e["name"], err, at, "name"), half=safe.text(e["half"], err, at, "half"),
            source=safe.text(e.get("source", ""), err, at, "source", empty=True),
            frame=safe.integer(e["frame"], err, at, "frame", -1, safe.FRAMES_MAX),
            box=safe.box(e["box"], err, at), edges=edges, joints=joints, support=support,
            crop=crop, silhouettes=silhouettes, patches=patches,
            mirrored=_flag(e.get("mirrored", False), at),
            step=safe.integer(e.get("step", 4), err, at, "step", 1, STEP_MAX))
    except KeyError as exc:
        _fail(path, f"{where}: missing field {exc}")
    except (TypeError, ValueError) as exc:
        if isinstance(exc, LibraryFormatError):
            raise
        _fail(path, f"{where}: {exc}")


def _flag(value, at) -> bool:
    if not isinstance(value, bool):
        safe.fail(LibraryFormatError, at, f"mirrored must be true or false, got {value!r}")
    return value
