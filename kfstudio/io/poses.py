"""Poses from the tools people already use: COCO keypoints JSON, CVAT for video 1.1 XML,
DeepLabCut CSV (three or four header rows) and OpenPose JSON folders in; DeepLabCut's CSV
layout out. Joint names are matched to a skeleton by name (``map_joints``).

An import is a ``Poses``: per frame and joint x, y, visible and confidence under the file's
own joint names; ``to_track`` maps it onto a skeleton as a Track whose provenance is
"imported" (reviewed and corrected in the studio like a matched track).
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from ..model import PROVENANCE, Skeleton, Track
from . import safe
from .atomic import write_text_atomic

POSE_FORMATS = ("coco", "cvat", "dlc", "dlc-project", "openpose")  # read here
# read through sleap-io (io.sleap): SLEAP, NWB, Label Studio, DeepLabCut .h5, Ultralytics
# pose datasets, SLEAP analysis HDF5
SLEAP_READ = ("slp", "nwb", "labelstudio", "dlc-h5", "ultralytics", "analysis-h5")
ALL_FORMATS = POSE_FORMATS + SLEAP_READ
# OpenPose's models, keypoints in output order
OPENPOSE = {
    "body25": ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
               "MidHip", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye",
               "REar", "LEar", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe",
               "RHeel"),
    "body25b": ("Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow",
                "RElbow", "LWrist", "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle",
                "RAnkle", "Neck", "Head", "LBigToe", "LSmallToe", "LHeel", "RBigToe",
                "RSmallToe", "RHeel"),
    "coco18": ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
               "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar",
               "LEar"),
}
MIN_CONFIDENCE = 0.1  # OpenPose points below this confidence are taken as not visible


class PosesFormatError(ValueError):
    """A pose file that cannot be read; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class Poses:
    """Joints (N, J, 4): x, y, visible (0/1), confidence, under ``names``; ``edges`` by index
    where the file has a skeleton."""

    names: tuple[str, ...]
    joints: np.ndarray
    edges: tuple[tuple[int, int], ...] = ()
    source: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return len(self.joints)


# -- names ------------------------------------------------------------------------------------
def name_key(name: str) -> str:
    """A joint name normalised for matching: "RShoulder", "right_shoulder", "r-shoulder" and
    "R Shoulder" all give "rshoulder"."""
    n = re.sub(r"(?<=[a-z])(?=[A-Z])", "_", name.strip())  # camelCase -> camel_Case
    n = re.sub(r"^([RL])(?=[A-Z])", r"\1_", n)  # RShoulder -> R_Shoulder
    n = n.lower()
    n = re.sub(r"\bright\b|^right(?=[_\- ])", "r", n)
    n = re.sub(r"\bleft\b|^left(?=[_\- ])", "l", n)
    return re.sub(r"[^a-z0-9]", "", n)


def parse_joint_map(text: str | None) -> dict[str, str]:
    """``"head=face,neck=throat"`` -> {"head": "face", ...} (skeleton joint = file joint)."""
    out: dict[str, str] = {}
    for part in (text or "").split(","):
        if not part.strip():
            continue
        if "=" not in part:
            raise ValueError(f"--joint-map takes JOINT=NAME pairs separated by commas, got "
                             f"{part!r}")
        a, b = (s.strip() for s in part.split("=", 1))
        if not a or not b:
            raise ValueError(f"--joint-map: empty name in {part!r}")
        out[a] = b
    return out


def map_joints(skeleton_names, file_names, joint_map: dict[str, str] | None = None
               ) -> tuple[list[int], list[str]]:
    """For each skeleton joint the index of its file joint (-1: absent), and notes on what
    was not matched. ``joint_map`` (skeleton joint -> file joint) wins over matching names,
    which are compared exactly, then normalised (``name_key``)."""
    joint_map = dict(joint_map or {})
    unknown = [a for a in joint_map if a not in skeleton_names]
    if unknown:
        raise ValueError(f"--joint-map names {unknown}, not joints of the skeleton "
                         f"{list(skeleton_names)}")
    missing_src = [b for b in joint_map.values() if b not in file_names]
    if missing_src:
        raise ValueError(f"--joint-map names {missing_src}, not in the file's joints "
                         f"{list(file_names)}")
    keys = {}
    for i, n in enumerate(file_names):
        keys.setdefault(name_key(n), i)
    out = []
    for name in skeleton_names:
        if name in joint_map:
            out.append(list(file_names).index(joint_map[name]))
        elif name in file_names:
            out.append(list(file_names).index(name))
        else:
            out.append(keys.get(name_key(name), -1))
    notes = []
    absent = [n for n, i in zip(skeleton_names, out, strict=True) if i < 0]
    if absent:
        notes.append(f"not in the file, so not visible: {', '.join(absent)}")
    extra = [n for i, n in enumerate(file_names) if i not in out]
    if extra:
        notes.append(f"in the file but not in the skeleton, ignored: {', '.join(extra)}")
    return out, notes


def to_track(poses: Poses, skeleton: Skeleton, joint_map=None, *, fps: float = 25.0,
             video: str = "") -> Track:
    """The poses on ``skeleton`` as a Track with provenance "imported" (or "none" where a
    joint is absent); ``notes`` of the mapping go into the track's meta."""
    idx, notes = map_joints(skeleton.joints, poses.names, joint_map)
    n, j = poses.n_frames, len(skeleton.joints)
    joints = np.zeros((n, j, 4), np.float32)
    prov = np.zeros((n, j), np.uint8)
    for k, i in enumerate(idx):
        if i >= 0:
            joints[:, k] = poses.joints[:, i]
            prov[:, k] = np.where(poses.joints[:, i, 2] > 0, PROVENANCE.index("imported"), 0)
    meta = {"imported_from": poses.source, "import_notes": poses.notes + notes}
    return Track(skeleton, float(fps), video, (), (), np.zeros((n, 0), np.int32),
                 np.zeros((n, 0), np.float32), joints, prov, meta)


# -- readers ----------------------------------------------------------------------------------
def detect_format(path) -> str:
    """The format of a pose file from its name, else from its first bytes."""
    path = Path(path)
    if path.is_dir():
        if (path / "config.yaml").exists():
            return "dlc-project"
        if (path / "data.yaml").exists():
            return "ultralytics"
        return "openpose"
    suffix = path.suffix.lower()
    by_suffix = {".xml": "cvat", ".csv": "dlc", ".slp": "slp", ".nwb": "nwb"}
    if suffix in by_suffix:
        return by_suffix[suffix]
    if suffix == ".h5":
        return "analysis-h5" if _is_analysis_h5(path) else "dlc-h5"
    if path.name == "config.yaml":
        return "dlc-project"
    if path.name == "data.yaml":
        return "ultralytics"
    sniffed = _sniff(path)
    if sniffed:
        return sniffed
    raise PosesFormatError(f"{path}: cannot tell the format from the name or the content; "
                           f"give --format ({', '.join(ALL_FORMATS)})")


def _sniff(path: Path) -> str | None:
    """coco, labelstudio, cvat or dlc from the start of a file (a .dlc, a .txt, no suffix)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096).lstrip()
    except OSError:
        return None
    if head.startswith(b"<"):
        return "cvat"
    if head.lower().startswith(b"scorer"):
        return "dlc"
    if head.startswith(b"["):
        return "labelstudio"  # Label Studio exports a list of tasks
    if head.startswith(b"{"):
        return "coco"
    return None


def _is_analysis_h5(path: Path) -> bool:
    try:
        import h5py
    except ImportError:
        return False
    try:
        with h5py.File(path, "r") as f:
            return "tracks" in f and "node_names" in f
    except Exception:
        return False


def read_poses(path, fmt: str = "auto", n_frames: int | None = None,
               openpose_model: str = "body25", *, track_name: str | None = None,
               instance: int | None = None) -> Poses:
    """Poses from a COCO, CVAT, DeepLabCut or OpenPose file, or any format of SLEAP_READ
    (``fmt`` "auto" guesses from the name, else the content); ``n_frames`` pads or checks
    the length; ``track_name`` / ``instance`` choose the person in a SLEAP-style file of
    several. Only PosesFormatError leaves it."""
    path = Path(path)
    fmt = detect_format(path) if fmt == "auto" else fmt
    if fmt in SLEAP_READ:
        if not path.exists():
            raise PosesFormatError(f"{path}: no such file or folder")
        from .sleap import read_labels

        return read_labels(path, fmt, n_frames, track_name=track_name, instance=instance)
    readers = {"coco": _read_coco, "cvat": _read_cvat, "dlc": _read_dlc,
               "dlc-project": _read_dlc_project,
               "openpose": lambda p, n: _read_openpose(p, n, openpose_model)}
    if fmt not in readers:
        raise PosesFormatError(f"{path}: unknown format {fmt!r}; choose from {ALL_FORMATS}")
    if not path.exists():
        raise PosesFormatError(f"{path}: no such file or folder")
    try:
        poses = readers[fmt](path, n_frames)
    except PosesFormatError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, OverflowError,
            ET.ParseError, csv.Error, UnicodeDecodeError, OSError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise PosesFormatError(f"{path}: not a readable {fmt} file ({msg})") from None
    if not np.isfinite(poses.joints).all():
        raise PosesFormatError(f"{path}: holds coordinates that are not finite")
    if np.abs(poses.joints[..., :2]).max(initial=0.0) > safe.COORD_MAX:
        raise PosesFormatError(f"{path}: holds coordinates beyond {safe.COORD_MAX:g} px, "
                               "which no video has")
    if n_frames is not None and poses.n_frames > n_frames:
        raise PosesFormatError(f"{path}: has frames up to {poses.n_frames - 1}, beyond the "
                               f"video's {n_frames}")
    return poses


def _frames_array(by_frame: dict[int, np.ndarray], n_joints: int, n_frames: int | None,
                  notes: list[str] | None = None):
    """(N, J, 4) joints from a frame -> (J, 4) map; N is ``n_frames`` (the video's; frames
    beyond it are left out, and ``notes`` hears how many) or the last frame + 1. A file may
    not declare more frames x joints than ``safe.cells_max()``: a frame number of 10^9 in
    a small file is refused before anything is allocated."""
    last = max(by_frame, default=-1)
    n = last + 1 if n_frames is None else n_frames
    if n * max(n_joints, 1) > safe.cells_max():
        raise PosesFormatError(f"frame {last} with {n_joints} joints asks for more than "
                               f"{safe.cells_max():,} frame joints (set KFSTUDIO_MAX_CELLS "
                               "to raise the limit)")
    out = np.zeros((n, n_joints, 4))
    beyond = [f for f in by_frame if not 0 <= f < n]
    for f, j in by_frame.items():
        if 0 <= f < n:
            out[f] = j
    if beyond and notes is not None:
        notes.append(f"{len(beyond)} frames outside the video's 0..{n - 1} left out "
                     f"(e.g. frame {sorted(beyond)[-1]})")
    return out


def _text(path: Path) -> str:
    if path.stat().st_size > safe.JSON_MAX:
        raise PosesFormatError(f"{path}: larger than the {safe.JSON_MAX} bytes allowed")
    return path.read_text(encoding="utf-8")


def _read_coco(path: Path, n_frames):
    doc = safe.parse_json(_text(path).encode("utf-8"), PosesFormatError, path)
    cats = doc.get("categories") or []
    cat = next((c for c in cats if c.get("keypoints")), None)
    if cat is None:
        raise PosesFormatError(f"{path}: no category with keypoints (not COCO keypoints)")
    names = tuple(str(n) for n in cat["keypoints"])
    edges = tuple((int(a) - 1, int(b) - 1) for a, b in cat.get("skeleton", []))  # 1-based
    images = sorted(doc.get("images", []), key=lambda m: m["id"])
    frame_of = {m["id"]: int(m.get("frame_index", i)) for i, m in enumerate(images)}
    best: dict[int, tuple] = {}
    for a in doc.get("annotations", []):
        if a.get("category_id") != cat["id"] or a["image_id"] not in frame_of:
            continue
        kp = np.asarray(a["keypoints"], np.float64).reshape(-1, 3)
        if len(kp) != len(names):
            raise PosesFormatError(f"{path}: annotation {a.get('id')} has {len(kp)} keypoints, "
                                   f"the category {len(names)}")
        f = frame_of[a["image_id"]]
        rank = (a.get("attributes", {}).get("track_id", 0) == 1, int((kp[:, 2] > 0).sum()))
        if f not in best or rank > best[f][0]:
            conf = a.get("attributes", {}).get("confidence")
            c = np.asarray(conf, np.float64) if conf is not None and len(conf) == len(names) \
                else np.where(kp[:, 2] > 0, 1.0, 0.0)
            j = np.column_stack([kp[:, 0], kp[:, 1], (kp[:, 2] == 2).astype(float), c])
            j[kp[:, 2] == 0] = 0.0
            best[f] = (rank, j)
    n_people = len({a.get("attributes", {}).get("track_id") for a in doc.get("annotations", [])})
    notes = [f"{n_people} tracks in the file; per frame the first track's (or the most "
             "complete) person was taken"] if n_people > 1 else []
    return Poses(names, _frames_array({f: v[1] for f, v in best.items()}, len(names), n_frames,
                                      notes), edges, f"COCO keypoints {path.name}", notes)


def _read_cvat(path: Path, n_frames):
    if path.stat().st_size > safe.JSON_MAX:
        raise PosesFormatError(f"{path}: larger than the {safe.JSON_MAX} bytes allowed")
    text = path.read_text(encoding="utf-8")
    if "<!DOCTYPE" in text or "<!ENTITY" in text:
        raise PosesFormatError(f"{path}: XML with a DOCTYPE or entities is refused")
    root = ET.fromstring(text)
    labels = root.findall("./meta/task/labels/label") or root.findall(".//labels/label")
    skel = next((lab for lab in labels if lab.findtext("type") == "skeleton"), None)
    if skel is None:
        raise PosesFormatError(f"{path}: no skeleton label (CVAT for video 1.1 skeleton "
                               "tracks are read)")
    sname = skel.findtext("name")
    names = tuple(lab.findtext("name") for lab in labels if lab.findtext("parent") == sname)
    edges = []
    svg = skel.findtext("svg") or ""
    ids = dict(re.findall(r'data-element-id="(\d+)"[^>]*data-label-name="([^"]+)"', svg))
    for a, b in re.findall(r'data-node-from="(\d+)"\s+data-node-to="(\d+)"', svg):
        if ids.get(a) in names and ids.get(b) in names:
            edges.append((names.index(ids[a]), names.index(ids[b])))
    tracks = [t for t in root.findall("track") if t.get("label") == sname]
    if not tracks:
        raise PosesFormatError(f"{path}: no track of the skeleton {sname!r}")
    by_frame: dict[int, np.ndarray] = {}
    for sk in tracks[0].findall("skeleton"):
        f = int(sk.get("frame"))
        j = np.zeros((len(names), 4))
        if sk.get("outside") == "1":
            by_frame[f] = j
            continue
        for p in sk.findall("points"):
            if p.get("label") not in names or p.get("outside") == "1":
                continue
            x, y = (float(v) for v in p.get("points").split(";")[0].split(","))
            vis = 0.0 if p.get("occluded") == "1" else 1.0
            j[names.index(p.get("label"))] = [x, y, vis, 1.0]
        by_frame[f] = j
    notes = [f"{len(tracks)} skeleton tracks; the first was read"] if len(tracks) > 1 else []
    return Poses(names, _frames_array(by_frame, len(names), n_frames, notes), tuple(edges),
                 f"CVAT {path.name}", notes)


def _frame_number(cells: list[str], row: int) -> int:
    last = cells[-1].strip()
    if re.fullmatch(r"\d+", last):
        return int(last)
    digits = re.findall(r"\d+", Path(last).stem)
    if digits:
        return int(digits[-1])
    return row


def _read_dlc(path: Path, n_frames):
    rows = list(csv.reader(io.StringIO(_text(path))))
    header = {}
    i = 0
    while i < len(rows) and rows[i] and rows[i][0].strip() in ("scorer", "individuals",
                                                              "bodyparts", "coords"):
        header[rows[i][0].strip()] = rows[i]
        i += 1
    if "bodyparts" not in header or "coords" not in header:
        raise PosesFormatError(f"{path}: not a DeepLabCut CSV (header rows scorer, bodyparts, "
                               "coords)")
    first = header.get("scorer", header["bodyparts"])
    n_index = 1
    while n_index < len(first) and not first[n_index].strip():
        n_index += 1
    parts, coords = header["bodyparts"][n_index:], header["coords"][n_index:]
    people = header.get("individuals", [""] * len(first))[n_index:]
    who = next((p for p in people if p), "")
    names: list[str] = []
    cols: dict[tuple[str, str], int] = {}
    for c, (bp, co, ind) in enumerate(zip(parts, coords, people, strict=False)):
        if ind != who:
            continue
        if bp not in names:
            names.append(bp)
        cols[(bp, co.strip())] = c + n_index
    by_frame = {}
    for r, row in enumerate(rows[i:]):
        if not row or not any(cell.strip() for cell in row):
            continue
        f = _frame_number(row[:n_index], r)
        j = np.zeros((len(names), 4))
        for k, bp in enumerate(names):
            x, y = (_num(row, cols.get((bp, c))) for c in ("x", "y"))
            lik = _num(row, cols.get((bp, "likelihood")))
            if math.isnan(x) or math.isnan(y):
                continue
            # a point with coordinates is located (DeepLabCut leaves the rest empty); its
            # likelihood is kept as the confidence, for a cut-off of your choice
            j[k] = [x, y, 1.0, 1.0 if math.isnan(lik) else lik]
        by_frame[f] = j
    notes = [f"individual {who!r} was read"] if who else []
    return Poses(tuple(names), _frames_array(by_frame, len(names), n_frames, notes), (),
                 f"DeepLabCut {path.name}", notes)


def _read_dlc_project(path: Path, n_frames):
    """A DeepLabCut project (its folder or config.yaml): the labels of its labeled-data
    folder, ``CollectedData_*.csv`` (frames named by the extracted images' numbers; sleap-io
    0.9.5 reads none of them without the images). Several videos' folders: the first, said
    in a note."""
    folder = path.parent if path.is_file() else path
    found = sorted((folder / "labeled-data").glob("*/CollectedData_*.csv"))
    if not found:
        raise PosesFormatError(f"{path}: no labeled-data/*/CollectedData_*.csv in the project")
    poses = _read_dlc(found[0], n_frames)
    notes = list(poses.notes)
    if len(found) > 1:
        notes.append(f"{len(found)} labelled videos in the project; {found[0].parent.name} "
                     "was read")
    return Poses(poses.names, poses.joints, poses.edges,
                 f"DeepLabCut project {folder.name} ({found[0].parent.name})", notes)


def _num(row, c) -> float:
    if c is None or c >= len(row) or not row[c].strip():
        return math.nan
    v = float(row[c])
    if math.isinf(v):
        raise ValueError(f"a coordinate is {row[c]}")
    return v


def _read_openpose(path: Path, n_frames, model: str):
    if model not in OPENPOSE:
        raise PosesFormatError(f"unknown OpenPose model {model!r}; choose from {list(OPENPOSE)}")
    names = OPENPOSE[model]
    files = sorted(path.glob("*.json"))
    if not files:
        raise PosesFormatError(f"{path}: no OpenPose .json files in the folder")
    by_frame = {}
    for order, f in enumerate(files):
        digits = re.findall(r"\d+", f.stem.replace("_keypoints", ""))
        frame = int(digits[-1]) if digits else order
        doc = safe.parse_json(_text(f).encode("utf-8"), PosesFormatError, f)
        people = doc.get("people", [])
        kps = [np.asarray(p["pose_keypoints_2d"], np.float64).reshape(-1, 3) for p in people]
        kps = [k for k in kps if len(k) == len(names)]
        if len(people) and not kps:
            raise PosesFormatError(f"{f}: keypoints are not {len(names)} per person (give the "
                                   f"OpenPose model: {list(OPENPOSE)})")
        j = np.zeros((len(names), 4))
        if kps:
            best = max(kps, key=lambda k: k[:, 2].mean())  # the most confident person
            seen = best[:, 2] >= MIN_CONFIDENCE
            j[:, 0], j[:, 1] = best[:, 0] * seen, best[:, 1] * seen
            j[:, 2], j[:, 3] = seen.astype(float), best[:, 2]
        by_frame[frame] = j
    if min(by_frame) > 0 and n_frames is None:
        by_frame = {f - min(by_frame): j for f, j in by_frame.items()}
    notes = ["per frame the most confident person"]
    return Poses(names, _frames_array(by_frame, len(names), n_frames, notes), (),
                 f"OpenPose {model} {path.name}", notes)


# -- DeepLabCut export ------------------------------------------------------------------------
def track_to_dlc(track: Track, scorer: str = "kfstudio") -> str:
    """DeepLabCut's prediction CSV: header rows scorer / bodyparts / coords (x, y,
    likelihood), index = frame number; joints not located are empty (NaN when read by
    ``pandas.read_csv(path, header=[0, 1, 2], index_col=0)``)."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    names = track.skeleton.joints
    w.writerow(["scorer"] + [scorer] * 3 * len(names))
    w.writerow(["bodyparts"] + [n for n in names for _ in range(3)])
    w.writerow(["coords"] + ["x", "y", "likelihood"] * len(names))
    none = PROVENANCE.index("none")
    for t in range(track.n_frames):
        row = [str(t)]
        for j in range(len(names)):
            x, y, vis, conf = track.joints[t, j]
            if track.provenance[t, j] == none or vis <= 0:
                row += ["", "", ""]
            else:
                row += [f"{x:.3f}", f"{y:.3f}", f"{conf:.4f}"]
        w.writerow(row)
    return out.getvalue()


def write_dlc(path, track: Track, scorer: str = "kfstudio") -> None:
    write_text_atomic(path, track_to_dlc(track, scorer))
