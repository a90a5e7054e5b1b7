"""Key-frame libraries: one ``.kfl`` file, a zip (spec: docs/library-format.md)."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import cv2
import numpy as np

from ..model import EdgeSet, Keyframe, Library, Skeleton
from .atomic import atomic_path
from .header import check_header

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
                    "skeleton": skeleton_to_dict(library.skeleton), "keyframes": entries}
        zf.writestr("manifest.json", json.dumps(manifest, indent=1))


def _fail(path, message: str):
    raise LibraryFormatError(f"{path}: {message}")


def read_library(path) -> Library:
    """Read and validate a library; every problem is reported with its place in the file."""
    path = Path(path)
    if not path.exists():
        _fail(path, "no such file")
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        _fail(path, "not a kfstudio library (not a zip file)")
    with zf:
        try:
            manifest = json.loads(zf.read("manifest.json"))
        except KeyError:
            _fail(path, "manifest.json is missing")
        except json.JSONDecodeError as exc:
            _fail(path, f"manifest.json is not valid JSON ({exc})")
        check_header(manifest, FORMAT, FORMAT_VERSION, f"{path}: manifest.json",
                     LibraryFormatError)
        try:
            skeleton = Skeleton(**{k: tuple(tuple(e) if isinstance(e, list) else e for e in v)
                                   for k, v in manifest["skeleton"].items()})
        except (KeyError, TypeError, ValueError) as exc:
            _fail(path, f"manifest.json: bad skeleton ({exc})")
        keyframes = [_read_keyframe(zf, path, i, entry)
                     for i, entry in enumerate(manifest.get("keyframes", []))]
    try:
        return Library(skeleton, tuple(keyframes))
    except ValueError as exc:
        _fail(path, str(exc))


def _member(zf, path, where, name):
    try:
        return zf.read(name)
    except KeyError:
        _fail(path, f"{where}: {name} is missing from the archive")


def _array(zf, path, where, name):
    try:
        return np.load(io.BytesIO(_member(zf, path, where, name)), allow_pickle=False)
    except ValueError as exc:
        _fail(path, f"{where}: {name} is not a numpy array ({exc})")


def _read_keyframe(zf, path, i: int, e: dict) -> Keyframe:
    where = f"key frame {i} ({e.get('name', '?')!r})"
    try:
        files = e["files"]
        edges = EdgeSet(_array(zf, path, where, files["edges_points"]),
                        _array(zf, path, where, files["edges_angles"]))
        support = tuple(np.asarray(s, dtype=np.int64)
                        for s in json.loads(_member(zf, path, where, files["support"])))
        crop = None
        if "crop" in files:
            raw = np.frombuffer(_member(zf, path, where, files["crop"]), np.uint8)
            crop = cv2.imdecode(raw, cv2.IMREAD_COLOR)
            if crop is None:
                _fail(path, f"{where}: {files['crop']} is not a PNG image")
        patches = _array(zf, path, where, files["patches"]) if "patches" in files else None
        return Keyframe(
            name=e["name"], half=e["half"], source=e.get("source", ""), frame=int(e["frame"]),
            box=tuple(float(v) for v in e["box"]), edges=edges,
            joints=np.asarray(e["joints"], dtype=np.float64), support=support, crop=crop,
            silhouettes=tuple(np.asarray(s, dtype=np.float64).reshape(-1, 2)
                              for s in e.get("silhouettes", [])),
            patches=patches, mirrored=bool(e.get("mirrored", False)), step=int(e.get("step", 4)))
    except KeyError as exc:
        _fail(path, f"{where}: missing field {exc}")
    except (TypeError, ValueError) as exc:
        if isinstance(exc, LibraryFormatError):
            raise
        _fail(path, f"{where}: {exc}")
