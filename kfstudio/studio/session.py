"""The studio's state: key frames, corrections, undo/redo and autosave, without a browser.

The state is a small JSON-able dict (key-frame specs and per-joint corrections); every edit
is a named operation that maps the state to a new one. Undo keeps the states before each
edit (a compound drag is committed once, at its end). Autosave: every operation is appended
to ``journal.jsonl`` (flushed and fsynced) and a snapshot ``project.json`` is written
atomically every few seconds and on close; reopening loads the snapshot and replays the
journal lines after it, so a killed process loses at most the operation in flight.
"""

from __future__ import annotations

import copy
import json
import os
import threading
import time
from pathlib import Path

import numpy as np

from ..io.atomic import write_bytes_atomic, write_text_atomic
from ..io.cache import digest
from ..io.header import check_header
from ..io.library import read_library
from ..model import Library, Skeleton
from .keyframes import build_keyframe

FORMAT, VERSION = "kfstudio-project", 1
SNAPSHOT_SECONDS = 5.0
HALVES = ("upper", "lower", "whole")


class ProjectFormatError(ValueError):
    """A project folder whose files are not a kfstudio project (the message says why)."""


def empty_state(video: str) -> dict:
    return {"video": video, "keyframes": [], "corrections": {}}


class Session:
    """One video's annotation state, safe to call from several threads."""

    def __init__(self, video, project_dir=None, skeleton: Skeleton | None = None):
        self.video = str(video)
        self.project = Path(project_dir) if project_dir else Path(video).with_suffix(
            ".kfstudio")
        self.project.mkdir(parents=True, exist_ok=True)
        (self.project / "imported").mkdir(exist_ok=True)
        self.skeleton = skeleton or Skeleton.person()
        self.lock = threading.RLock()
        self.state = empty_state(Path(self.video).name)
        self.undo_stack: list[dict] = []
        self.redo_stack: list[dict] = []
        self.seq = 0
        self._last_snapshot = 0.0
        self._keyframes: dict[str, object] = {}
        self._drag_before: dict | None = None
        self.listeners: list = []
        self._load()
        self._journal = open(self.project / "journal.jsonl", "a", encoding="utf-8")

    # -- persistence ---------------------------------------------------------------------------
    def _load(self) -> None:
        snap = self.project / "project.json"
        if snap.exists():
            try:
                doc = json.loads(snap.read_text())
            except json.JSONDecodeError as exc:
                raise ProjectFormatError(f"{snap}: not JSON ({exc})") from None
            check_header(doc, FORMAT, VERSION, str(snap), ProjectFormatError)
            self.state, self.seq = doc["state"], int(doc["seq"])
            self.undo_stack, self.redo_stack = doc.get("undo", []), doc.get("redo", [])
        journal = self.project / "journal.jsonl"
        if journal.exists():
            for line in journal.read_text(encoding="utf-8").splitlines():
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    break  # a line cut short by a crash: everything before it is kept
                if entry["seq"] > self.seq:
                    self._apply(entry["op"], entry["args"], record=False)
                    self.seq = entry["seq"]

    def snapshot(self) -> None:
        """Write project.json atomically and start a fresh journal."""
        with self.lock:
            doc = {"format": FORMAT, "format_version": VERSION, "seq": self.seq,
                   "state": self.state, "undo": self.undo_stack[-200:],
                   "redo": self.redo_stack[-200:]}
            write_text_atomic(self.project / "project.json", json.dumps(doc))
            self._journal.close()
            write_bytes_atomic(self.project / "journal.jsonl", b"")
            self._journal = open(self.project / "journal.jsonl", "a", encoding="utf-8")
            self._last_snapshot = time.monotonic()

    def close(self) -> None:
        self.snapshot()
        self._journal.close()

    def _record(self, op: str, args: dict) -> None:
        self.seq += 1
        self._journal.write(json.dumps({"seq": self.seq, "op": op, "args": args}) + "\n")
        self._journal.flush()
        os.fsync(self._journal.fileno())
        if time.monotonic() - self._last_snapshot > SNAPSHOT_SECONDS:
            self.snapshot()

    # -- applying operations -----------------------------------------------------------------
    def _apply(self, op: str, args: dict, record: bool = True) -> None:
        with self.lock:
            if op == "undo":
                if not self.undo_stack:
                    return
                self.redo_stack.append(self.state)
                self.state = self.undo_stack.pop()
            elif op == "redo":
                if not self.redo_stack:
                    return
                self.undo_stack.append(self.state)
                self.state = self.redo_stack.pop()
            else:
                new = copy.deepcopy(self.state)
                OPS[op](self, new, **args)
                self.undo_stack.append(self.state)
                self.redo_stack.clear()
                self.state = new
            if record:
                self._record(op, args)
        for listener in list(self.listeners):
            listener(op)

    def edit(self, op: str, **args) -> None:
        """Apply one named edit (see OPS) as one undo step, journaled."""
        if op not in OPS:
            raise ValueError(f"unknown edit {op!r}; edits are {sorted(OPS)}")
        self._apply(op, args)

    def undo(self) -> None:
        self._apply("undo", {})

    def redo(self) -> None:
        self._apply("redo", {})

    # -- compound drags: live updates, one undo step at the end ------------------------------
    def drag(self, op: str, **args) -> None:
        """Preview an edit during a drag (not journaled, no undo step)."""
        with self.lock:
            if self._drag_before is None:
                self._drag_before = copy.deepcopy(self.state)
            OPS[op](self, self.state, **args)
        for listener in list(self.listeners):
            listener(op)

    def end_drag(self, op: str, **args) -> None:
        """Commit a drag: the state before it is its one undo step."""
        with self.lock:
            before, self._drag_before = self._drag_before, None
            if before is not None:
                self.state = before
            new = copy.deepcopy(self.state)
            OPS[op](self, new, **args)
            self.undo_stack.append(self.state)
            self.redo_stack.clear()
            self.state = new
            self._record(op, args)
        for listener in list(self.listeners):
            listener(op)

    # -- queries -------------------------------------------------------------------------------
    def keyframe_specs(self) -> list[dict]:
        with self.lock:
            return copy.deepcopy(self.state["keyframes"])

    def spec(self, name: str) -> dict:
        for k in self.state["keyframes"]:
            if k["name"] == name:
                return k
        raise KeyError(f"no key frame named {name!r}")

    def keyframe_at(self, frame: int) -> dict | None:
        here = Path(self.video).name
        for k in self.state["keyframes"]:
            if k["frame"] == frame and (not k.get("imported") or k.get("source") == here):
                return k
        return None

    def corrections(self) -> dict[int, dict[int, list[float]]]:
        with self.lock:
            return {int(f): {int(j): v for j, v in c.items()}
                    for f, c in self.state["corrections"].items()}

    def regions(self) -> dict[int, list[float]]:
        """Regions of interest the user drew on frames that are not key frames."""
        with self.lock:
            return {int(f): list(b) for f, b in self.state.get("regions", {}).items()}

    def library(self, image_of) -> Library:
        """The key frames as a Library; ``image_of(frame)`` gives a frame's image (BGR)."""
        out = []
        for spec in self.keyframe_specs():
            key = digest(json.dumps(spec, sort_keys=True))
            if key not in self._keyframes:
                self._keyframes[key] = build_keyframe(spec, image_of, self.skeleton,
                                                      self.project / "imported", self.video)
            out.append(self._keyframes[key])
        return Library(self.skeleton, tuple(out))

    def import_library(self, data: bytes) -> list[str]:
        """Add the key frames of an uploaded .kfl (kept in the project); returns their names."""
        name = f"{digest(data)}.kfl"
        path = self.project / "imported" / name
        write_bytes_atomic(path, data)
        lib = read_library(path)  # a clear LibraryFormatError for a bad file
        self.edit("import_keyframes", file=name, names=[k.name for k in lib.keyframes])
        return [k.name for k in lib.keyframes]


# -- the edits: (session, state to change in place, **args) -------------------------------------
def _joints(skeleton: Skeleton) -> list[list[float]]:
    return [[0.0, 0.0, 0.0] for _ in skeleton.joints]


def _unique(state: dict, name: str) -> str:
    names = {k["name"] for k in state["keyframes"]}
    if name not in names:
        return name
    i = 2
    while f"{name}_{i}" in names:
        i += 1
    return f"{name}_{i}"


def op_add_keyframe(s: Session, st: dict, frame: int, name: str, half: str = "upper",
                    joints=None) -> None:
    if half not in HALVES:
        raise ValueError(f"half must be one of {HALVES}, got {half!r}")
    st["keyframes"].append({"name": _unique(st, name), "half": half, "frame": int(frame),
                            "joints": joints or _joints(s.skeleton), "box": None,
                            "silhouette": [], "closed": False, "erase": [], "imported": None})


def op_remove_keyframe(s: Session, st: dict, name: str) -> None:
    st["keyframes"] = [k for k in st["keyframes"] if k["name"] != name]


def _find(st: dict, name: str) -> dict:
    for k in st["keyframes"]:
        if k["name"] == name:
            return k
    raise KeyError(f"no key frame named {name!r}")


def op_rename_keyframe(s: Session, st: dict, name: str, new_name: str) -> None:
    new_name = new_name.strip()
    if not new_name:
        raise ValueError("a key frame needs a name")
    if new_name != name and any(k["name"] == new_name for k in st["keyframes"]):
        raise ValueError(f"there is already a key frame named {new_name!r}")
    _find(st, name)["name"] = new_name


def op_set_half(s: Session, st: dict, name: str, half: str) -> None:
    if half not in HALVES:
        raise ValueError(f"half must be one of {HALVES}, got {half!r}")
    _find(st, name)["half"] = half


def op_set_joint(s: Session, st: dict, name: str, joint: int, x: float, y: float,
                 visible: float = 1.0) -> None:
    _find(st, name)["joints"][int(joint)] = [float(x), float(y), float(visible)]


def op_toggle_visible(s: Session, st: dict, name: str, joint: int) -> None:
    j = _find(st, name)["joints"][int(joint)]
    j[2] = 0.0 if j[2] > 0 else 1.0


def op_set_box(s: Session, st: dict, name: str, box) -> None:
    x0, y0, x1, y1 = (float(v) for v in box)
    if x1 - x0 < 4 or y1 - y0 < 4:
        raise ValueError(f"the region of interest is too small: {box}")
    _find(st, name)["box"] = [x0, y0, x1, y1]


def op_add_vertex(s: Session, st: dict, name: str, x: float, y: float) -> None:
    _find(st, name)["silhouette"].append([float(x), float(y)])


def op_move_vertex(s: Session, st: dict, name: str, index: int, x: float, y: float) -> None:
    _find(st, name)["silhouette"][int(index)] = [float(x), float(y)]


def op_delete_vertex(s: Session, st: dict, name: str, index: int) -> None:
    del _find(st, name)["silhouette"][int(index)]


def op_close_silhouette(s: Session, st: dict, name: str, closed: bool = True) -> None:
    k = _find(st, name)
    if closed and len(k["silhouette"]) < 3:
        raise ValueError("a silhouette needs at least 3 vertices to close")
    k["closed"] = bool(closed)


def op_erase_edges(s: Session, st: dict, name: str, box) -> None:
    _find(st, name)["erase"].append([float(v) for v in box])


def op_correct_joint(s: Session, st: dict, frame: int, joint: int, x: float, y: float,
                     visible: float = 1.0) -> None:
    st["corrections"].setdefault(str(int(frame)), {})[str(int(joint))] = [
        float(x), float(y), float(visible)]


def op_clear_correction(s: Session, st: dict, frame: int) -> None:
    st["corrections"].pop(str(int(frame)), None)


def op_set_region(s: Session, st: dict, frame: int, box) -> None:
    """The region of interest of a frame that is not a key frame: an anchor of the region
    tracker (it fixes that frame's region without making a key frame)."""
    x0, y0, x1, y1 = (float(v) for v in box)
    if not all(np.isfinite([x0, y0, x1, y1])) or x1 - x0 < 4 or y1 - y0 < 4:
        raise ValueError(f"the region of interest is too small: {box}")
    if int(frame) < 0:
        raise ValueError(f"frame must be >= 0, got {frame}")
    st.setdefault("regions", {})[str(int(frame))] = [x0, y0, x1, y1]


def op_clear_region(s: Session, st: dict, frame: int) -> None:
    st.setdefault("regions", {}).pop(str(int(frame)), None)


def op_import_keyframes(s: Session, st: dict, file: str, names: list[str]) -> None:
    lib = read_library(s.project / "imported" / file)
    for n in names:
        k = lib.get(n)
        st["keyframes"].append({"name": _unique(st, n), "half": k.half, "frame": int(k.frame),
                                "joints": k.joints.tolist(), "box": list(map(float, k.box)),
                                "silhouette": [], "closed": False, "erase": [],
                                "source": Path(k.source).name,
                                "imported": {"file": file, "name": n}})


def op_promote(s: Session, st: dict, frame: int, name: str, half: str, joints) -> None:
    op_add_keyframe(s, st, frame, name, half, [list(map(float, j)) for j in joints])
    st["corrections"].pop(str(int(frame)), None)


OPS = {name[3:]: fn for name, fn in globals().items() if name.startswith("op_")}


def as_array(joints) -> np.ndarray:
    return np.asarray(joints, dtype=np.float64).reshape(-1, 3)
