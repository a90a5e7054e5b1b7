"""The studio's state: key frames, corrections, undo/redo and autosave, without a browser.

The state is a small JSON-able dict (key-frame specs and per-joint corrections); every edit
is a named operation that maps the state to a new one (``studio.edits``). Undo keeps the
states before each edit (a compound drag is committed once, at its end). Autosave: every
operation is appended to ``journal.jsonl`` (flushed and fsynced) and a snapshot
``project.json`` is written atomically every few seconds and on close; reopening loads the
snapshot and replays the journal lines after it, so a killed process loses at most the
operation in flight.

Several clients may edit at once. Every edit is applied to the current state under one lock,
so the journal is the order the edits happened in and replaying it gives the live state. An
edit whose target no longer exists (a joint of a key frame another client deleted) is
refused with a message and never journaled. A drag shows its preview on top of the current
state (per client) and commits as one ordinary edit at its end; it never restores a state
from before the drag. Undo and redo are one shared, linear history (the last edit, whoever
made it), capped at UNDO_LIMIT steps in memory and in the snapshot alike, so a reopened
project is the live one.

A damaged journal line (cut short, not UTF-8, an unknown op, wrong arguments) is skipped
and reported; everything that can be applied before and after it is kept, and the original
journal is kept aside as ``journal.jsonl.rejected-<time>``.
"""

from __future__ import annotations

import copy
import json
import os
import threading
import time
from pathlib import Path

from ..io import safe
from ..io.atomic import atomic_path, remove_older, write_bytes_atomic, write_text_atomic
from ..io.cache import digest, user_data_dir
from ..io.header import check_header
from ..io.library import read_library
from ..io.skeleton import skeleton_from_spec, skeleton_to_spec
from ..model import Library, Skeleton
from .edits import OPS, EditRefused, check_state, keyframes_at
from .keyframes import build_keyframe, imported_path

FORMAT, VERSION = "kfstudio-project", 1
SNAPSHOT_SECONDS = 5.0
UNDO_LIMIT = 500
ORPHAN_SECONDS = 60.0  # temp files older than this are left over from a killed process


class ProjectFormatError(ValueError):
    """A project folder whose files are not a kfstudio project (the message says why)."""


def default_project_dir(video) -> Path:
    """A video's project folder when none is given: ``projects/STEM-HASH`` in the per-user
    data folder (never beside the video); a ``VIDEO.kfstudio`` folder that an earlier
    kfstudio made beside the video is still used."""
    legacy = Path(video).with_suffix(".kfstudio")
    if (legacy / "project.json").exists() or (legacy / "journal.jsonl").exists():
        return legacy
    return user_data_dir() / "projects" / f"{safe_stem(video)}-{digest(str(Path(video).resolve()))}"


def safe_stem(video) -> str:
    """A video's name as a folder name that stays where it is put: ``...mp4`` has the stem
    ``..``, which as a project folder would be the folder above. Any other stem is kept as
    it is (the projects made before are found again)."""
    stem = Path(video).stem
    if not stem.strip(".") or any(c in stem for c in "/\\\0"):
        return f"video-{digest(str(Path(video).name))}"
    return stem


def clean_orphans(folder: Path, max_age: float = ORPHAN_SECONDS) -> list[Path]:
    """Remove temp files of atomic writes (``.NAME.XXXX``) a killed process left behind."""
    return remove_older(Path(folder).glob(".*.*"), max_age)


STATE_DEPTH = 32  # a project's JSON is a few levels deep; far deeper is not one kfstudio wrote


def too_deep(doc, limit: int) -> bool:
    """Whether ``doc`` (parsed JSON) nests lists and objects more than ``limit`` deep
    (walked without recursion)."""
    stack = [(doc, 0)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, dict):
            value = value.values()
        elif not isinstance(value, list):
            continue
        if depth >= limit:
            return True
        stack.extend((v, depth + 1) for v in value if isinstance(v, (dict, list)))
    return False


def describe(op: str, args: dict) -> str:
    """An edit in words, for what undo says: "set joint 6 of key frame k"."""
    words = op.replace("_", " ")
    if "joint" in args and isinstance(args["joint"], int):
        words += f" {args['joint']}"
    if "name" in args:
        words += f" of {args['name']!r}" if "joint" in args else f" {args['name']!r}"
    if "frame" in args:
        words += f" at frame {args['frame']}"
    return words


def empty_state(video: str) -> dict:
    return {"video": video, "keyframes": [], "corrections": {}}


class Session:
    """One video's annotation state, safe to call from several threads."""

    def __init__(self, video, project_dir=None, skeleton: Skeleton | None = None):
        self.video = str(video)
        self.project = Path(project_dir) if project_dir else default_project_dir(video)
        self.project.mkdir(parents=True, exist_ok=True)
        (self.project / "imported").mkdir(exist_ok=True)
        for folder in (self.project, self.project / "imported"):
            clean_orphans(folder)
        # the skeleton the project was made with is stored in its snapshot, so a project made
        # with another library's skeleton reopens without it; a skeleton given here wins
        self._given_skeleton = skeleton
        self.base_skeleton = skeleton or Skeleton.person()
        self._skeletons: dict[str, Skeleton] = {}
        self.lock = threading.RLock()
        self.state = empty_state(Path(self.video).name)
        self.undo_stack: list[dict] = []
        self.redo_stack: list[dict] = []
        self._undo_names: list[str] = []
        self._redo_names: list[str] = []
        self.seq = 0
        self._last_snapshot = 0.0
        self._keyframes: dict[str, object] = {}
        self._previews: dict[object, tuple[str, dict]] = {}
        self._live: dict | None = None
        self.listeners: list = []
        self.recovery: list[str] = []  # journal lines skipped when the project was opened
        self._journal = None
        self.settings = self._load_settings()
        self._load()
        self._journal = open(self.project / "journal.jsonl", "a", encoding="utf-8")
        if self.recovery:
            self.snapshot()  # the recovered state becomes the project; the bad journal is aside

    # -- the skeleton: the project's own when the user edited it, else the one it opened with
    def skeleton_in(self, state: dict) -> Skeleton:
        spec = state.get("skeleton") if isinstance(state, dict) else None
        if spec is None:
            return self.base_skeleton
        if not isinstance(spec, dict):
            raise ValueError('"skeleton" must be an object')
        key = json.dumps(spec, sort_keys=True)
        if key not in self._skeletons:
            self._skeletons[key] = skeleton_from_spec(spec)
        return self._skeletons[key]

    @property
    def skeleton(self) -> Skeleton:
        return self.skeleton_in(self.live_state())

    # -- persistence ---------------------------------------------------------------------------
    def _load(self) -> None:
        """The snapshot, then the journal after it. A damaged snapshot (cut short, empty, not
        UTF-8, not valid) falls back on the previous one and both journals since (each edit
        once, by its sequence number); the damaged file is kept aside and said so. A
        snapshot from a newer kfstudio is refused, not replaced."""
        snap = self.project / "project.json"
        prev = self.project / "project.prev.json"
        journals = [self.project / "journal.jsonl"]
        try:
            if not snap.exists() and prev.exists():  # stopped while a snapshot was written
                raise ProjectFormatError("project.json is missing")
            self._load_snapshot(snap)
        except ProjectFormatError as exc:
            if "newer kfstudio" in str(exc) or not prev.exists():
                raise
            if snap.exists():
                aside = snap.with_name(f"project.json.damaged-{time.strftime('%Y%m%d-%H%M%S')}")
                os.replace(snap, aside)
                self.recovery.append(f"project.json could not be read ({_message(exc)}); "
                                     f"opened from the previous snapshot and the journal "
                                     f"(the damaged file is kept as {aside.name})")
            self.state, self.seq = empty_state(Path(self.video).name), 0
            self.undo_stack, self.redo_stack = [], []
            self._load_snapshot(prev)
            journals.insert(0, self.project / "journal.prev.jsonl")
        for journal in journals:
            self._replay(journal)
        for k in self.state.get("keyframes", []):
            imported = k.get("imported") if isinstance(k, dict) else None
            if isinstance(imported, dict) and not (
                    self.project / "imported" / str(imported.get("file"))).is_file():
                self.recovery.append(f"key frame {k.get('name')!r}: its library "
                                     f"{imported.get('file')} is missing from the project's "
                                     "imported/ folder; import it again to match with it")

    def _load_snapshot(self, snap: Path) -> None:
        if snap.exists():
            doc = safe.read_json_file(snap, ProjectFormatError)
            check_header(doc, FORMAT, VERSION, str(snap), ProjectFormatError)
            seq = doc.get("seq")
            if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
                raise ProjectFormatError(f"{snap}: \"seq\" must be an integer >= 0")
            undo, redo = doc.get("undo", []), doc.get("redo", [])
            if not isinstance(undo, list) or not isinstance(redo, list):
                raise ProjectFormatError(f"{snap}: \"undo\" and \"redo\" must be lists")
            if too_deep(doc, STATE_DEPTH):  # every edit would copy it, and recurse past Python's
                raise ProjectFormatError(f"{snap}: nested more than {STATE_DEPTH} levels deep")
            stored = doc.get("skeleton")
            if self._given_skeleton is None and stored is not None:
                try:
                    self.base_skeleton = skeleton_from_spec(stored)
                except ValueError as exc:
                    raise ProjectFormatError(f"{snap}: skeleton: {exc}") from None
            for where, st in ([("state", doc.get("state"))] + [("undo", u) for u in undo]
                              + [("redo", r) for r in redo]):
                try:
                    check_state(st, self.skeleton_in(st))
                except ValueError as exc:
                    raise ProjectFormatError(f"{snap}: {where}: {exc}") from None
            self.state, self.seq = doc["state"], seq
            self.undo_stack, self.redo_stack = undo[-UNDO_LIMIT:], redo[-UNDO_LIMIT:]

    def _replay(self, journal: Path) -> None:
        if not journal.exists():
            return
        try:
            raw = journal.read_bytes()
        except OSError as exc:
            raise ProjectFormatError(f"{journal}: cannot be read ({exc})") from None
        lines = raw.split(b"\n")
        skipped = len(self.recovery)
        for number, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                entry = _journal_entry(line)
                if entry["seq"] <= self.seq:
                    continue  # already in the snapshot
                self._apply(entry["op"], entry["args"], record=False, notify=False)
                self.seq = entry["seq"]
            except (ValueError, KeyError, TypeError, IndexError) as exc:
                cut = number == len(lines) and not raw.endswith(b"\n")
                why = "cut short (the edit in flight when the studio stopped)" if cut \
                    else _message(exc)
                label = "journal" if journal.name == "journal.jsonl" else "previous journal"
                self.recovery.append(f"{label} line {number}: skipped, {why}")
        if len(self.recovery) > skipped:
            aside = journal.with_name(
                f"{journal.name}.rejected-{time.strftime('%Y%m%d-%H%M%S')}")
            write_bytes_atomic(aside, raw)
            self.recovery.append(f"the original journal is kept as {aside.name}")

    def snapshot(self) -> None:
        """Write project.json atomically and start a fresh journal."""
        with self.lock:
            doc = {"format": FORMAT, "format_version": VERSION, "seq": self.seq,
                   "state": self.state, "undo": self.undo_stack, "redo": self.redo_stack,
                   "skeleton": skeleton_to_spec(self.base_skeleton)}
            # the snapshot before and the edits since it stay one generation, so that a
            # damaged snapshot can be rebuilt from them (_load)
            self._journal.close()
            snap, journal = self.project / "project.json", self.project / "journal.jsonl"
            if snap.exists():
                os.replace(snap, self.project / "project.prev.json")
                if journal.exists():
                    os.replace(journal, self.project / "journal.prev.jsonl")
            write_text_atomic(snap, json.dumps(doc))
            write_bytes_atomic(journal, b"")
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
    def _apply(self, op: str, args: dict, record: bool = True, notify: bool = True
               ) -> str | None:
        """Apply ``op``; returns what it did in words (for undo and redo: the step undone
        or redone; None when there was none)."""
        with self.lock:
            before = self.state
            said = None
            if op == "undo":
                if not self.undo_stack:
                    return None
                self.redo_stack.append(self.state)
                self.state = self.undo_stack.pop()
                said = self._undo_names.pop() if self._undo_names else "an earlier edit"
                self._redo_names.append(said)
            elif op == "redo":
                if not self.redo_stack:
                    return None
                self.undo_stack.append(self.state)
                self.state = self.redo_stack.pop()
                said = self._redo_names.pop() if self._redo_names else "an edit"
                self._undo_names.append(said)
            else:
                if op not in OPS:
                    raise EditRefused(f"unknown edit {op!r}; edits are {sorted(OPS)}")
                if not isinstance(args, dict):
                    raise EditRefused(f"{op}: the arguments must be an object")
                new = copy.deepcopy(self.state)
                try:
                    OPS[op](self, new, **args)
                    # the key frames, and the one frame the edit names (not every frame's
                    # corrections again: an edit stays cheap in a long-corrected video)
                    check_state(new, self.skeleton_in(new), frames=[args.get("frame")])
                except EditRefused:
                    raise
                except KeyError as exc:
                    raise EditRefused(_message(exc)) from None
                except (TypeError, ValueError, IndexError, OverflowError) as exc:
                    raise EditRefused(f"{op}: {_message(exc)}") from None
                self.undo_stack.append(self.state)
                del self.undo_stack[:-UNDO_LIMIT]
                self.redo_stack.clear()
                self.state = new
                said = describe(op, args)
                # names of the steps, for what undo says (a project reopened from its
                # snapshot has its history but not the names: "an earlier edit")
                self._undo_names.append(said)
                del self._undo_names[:-len(self.undo_stack)]
                self._redo_names.clear()
            if self.state.get("skeleton") != before.get("skeleton"):
                self._previews.clear()  # their joints are indices of the old skeleton
            self._live = None
            if record:
                self._record(op, args)
        if notify:
            for listener in list(self.listeners):
                listener(op)
        return said

    def edit(self, op: str, **args) -> None:
        """Apply one named edit (see OPS) to the current state as one undo step, journaled;
        EditRefused (a ValueError) when it cannot apply (nothing changes then)."""
        if op not in OPS:
            raise EditRefused(f"unknown edit {op!r}; edits are {sorted(OPS)}")
        self._apply(op, args)

    def undo(self) -> str | None:
        """Undo one step; what it was, in words (None: nothing to undo)."""
        return self._apply("undo", {})

    def redo(self) -> str | None:
        return self._apply("redo", {})

    # -- drags: a live preview per client, one ordinary edit at the end ----------------------
    def drag(self, op: str, client=None, **args) -> None:
        """Preview an edit during ``client``'s drag: shown on top of the current state, not
        journaled, no undo step. A preview that no longer applies is dropped."""
        if op not in OPS:
            raise EditRefused(f"unknown edit {op!r}; edits are {sorted(OPS)}")
        with self.lock:
            self._previews[client] = (op, args)
            self._live = None
        for listener in list(self.listeners):
            listener(op)

    def end_drag(self, op: str, client=None, **args) -> None:
        """Commit ``client``'s drag as one edit on top of the current state (EditRefused
        when its target is gone, e.g. deleted by another client meanwhile)."""
        with self.lock:
            self._previews.pop(client, None)
            self._live = None
        self.edit(op, **args)

    def cancel_drag(self, client=None) -> None:
        with self.lock:
            self._previews.pop(client, None)
            self._live = None

    def live_state(self) -> dict:
        """The state with every client's drag preview applied (what the view shows)."""
        with self.lock:
            if not self._previews:
                return self.state
            if self._live is None:
                live = copy.deepcopy(self.state)
                for op, args in list(self._previews.values()):
                    try:
                        OPS[op](self, live, **args)
                    except (KeyError, TypeError, ValueError, IndexError, OverflowError):
                        pass  # its target is gone; end_drag will say so
                self._live = live
            return self._live

    # -- queries -------------------------------------------------------------------------------
    def keyframe_specs(self) -> list[dict]:
        with self.lock:
            return copy.deepcopy(self.live_state()["keyframes"])

    def spec(self, name: str) -> dict:
        for k in self.live_state()["keyframes"]:
            if k["name"] == name:
                return k
        raise KeyError(f"no key frame named {name!r}")

    def keyframe_at(self, frame: int, name: str | None = None) -> dict | None:
        """The key frame made from ``frame`` of this video (``name`` picks one where an
        upper and a lower key frame share the frame)."""
        found = self.keyframes_at(frame)
        return next((k for k in found if k["name"] == name), found[0] if found else None)

    def keyframes_at(self, frame: int) -> list[dict]:
        return keyframes_at(self.live_state(), self.video, frame)

    def foreign_keyframes(self) -> set[str]:
        """Names of the key frames imported from a library made on another video."""
        here = Path(self.video).name
        return {k["name"] for k in self.live_state()["keyframes"]
                if k.get("imported") and k.get("source") != here}

    def corrections(self, live: bool = True) -> dict[int, dict[int, list[float]]]:
        """{frame: {joint: [x, y, visible]}} the corrected joints; ``live``: with the drags
        in progress (what the view shows), else the committed ones alone."""
        with self.lock:
            state = self.live_state() if live else self.state
            return {int(f): {int(j): list(v) for j, v in c.items()}
                    for f, c in state["corrections"].items()}

    def regions(self) -> dict[int, list[float]]:
        """Regions of interest the user drew on frames that are not key frames."""
        with self.lock:
            return {int(f): list(b) for f, b in self.live_state().get("regions", {}).items()}

    def library(self, image_of) -> Library:
        """The key frames as a Library, with the project's fixed matching settings;
        ``image_of(frame)`` gives a frame's image (BGR)."""
        out = []
        for spec in self.keyframe_specs():
            key = digest(json.dumps(spec, sort_keys=True))
            if key not in self._keyframes:
                self._keyframes[key] = build_keyframe(spec, image_of, self.skeleton,
                                                      self.project / "imported", self.video)
            out.append(self._keyframes[key])
        return Library(self.skeleton, tuple(out), self.settings or None)

    # -- the matching settings, fixed at a half's first run ------------------------------------
    def _load_settings(self) -> dict:
        from ..io.library import settings_from_doc

        path = self.project / "settings.json"
        if not path.is_file():
            return {}
        try:
            doc = safe.parse_json(path.read_bytes(), ValueError, str(path))
            return settings_from_doc(doc, ValueError, str(path)) or {}
        except (OSError, ValueError) as exc:  # derived again at the next run: said, not fatal
            self.recovery.append(f"{path.name} could not be read ({exc}); the matching "
                                 "settings are derived again at the next run")
            return {}

    def pin_settings(self, library: Library) -> Library:
        """The library with each half's matching settings fixed: kept from the project's
        settings.json, or, for a half matched for the first time, derived from its key
        frames now and stored. Adding, removing or editing a key frame then changes no
        other key frame's matches (a new key frame is matched alone, the others stay
        cached). Not an edit: undo leaves them (they are the project's, not one key frame's)."""
        from ..track.pipeline import pinned

        fixed = pinned(replace_settings(library, self.settings)).settings
        with self.lock:
            if fixed != self.settings:
                self.settings = dict(fixed)
                write_text_atomic(self.project / "settings.json", json.dumps(fixed))
        return replace_settings(library, self.settings)

    # -- the key frames that anchor the region, fixed like the settings ----------------------
    def region_anchors(self) -> tuple[set[int], set[int]] | None:
        """(frames whose key frames anchor the region, frames of the key frames the last
        run saw) from ``anchors.json``; None before the first run, or when the file cannot
        be read (then every key frame anchors again)."""
        path = self.project / "anchors.json"
        if not path.is_file():
            return None
        try:
            doc = safe.parse_json(path.read_bytes(), ValueError, str(path))
            out = []
            for name in ("frames", "seen"):
                frames = doc.get(name) if isinstance(doc, dict) else None
                if not isinstance(frames, list) or not all(
                        isinstance(f, int) and not isinstance(f, bool) and f >= 0
                        for f in frames):
                    raise ValueError(f'"{name}" must be a list of frame numbers')
                out.append(set(frames))
            return out[0], out[1]
        except (OSError, ValueError):  # nothing is lost: the next run anchors them all
            return None

    def pin_region_anchors(self, frames, seen) -> None:
        """Keep ``frames`` as the key frames that anchor the region and ``seen`` as those
        this run judged (``track.region.anchoring_frames``). Not an edit: undo leaves it,
        like the settings."""
        doc = {"frames": sorted(int(f) for f in frames), "seen": sorted(int(f) for f in seen)}
        with self.lock:
            before = self.region_anchors()
            if before is None or before != (set(doc["frames"]), set(doc["seen"])):
                write_text_atomic(self.project / "anchors.json", json.dumps(doc))

    def import_library(self, data: bytes) -> list[str]:
        """Add the key frames of an uploaded .kfl; returns their names. The file is checked
        before it is kept: a rejected upload leaves nothing in the project."""
        from ..io.library import LibraryFormatError

        name = f"{digest(data)}.kfl"
        path = imported_path(self.project, name)
        with atomic_path(path) as tmp:
            tmp.write_bytes(data)
            try:
                lib = read_library(tmp)
            except LibraryFormatError as exc:  # name the upload, not the temp file
                raise LibraryFormatError(str(exc).replace(str(tmp), "the uploaded file")
                                         ) from None
            if not lib.keyframes:
                raise LibraryFormatError("the uploaded library holds no key frames")
        self.edit("import_keyframes", file=name, names=[k.name for k in lib.keyframes])
        return [k.name for k in lib.keyframes]


def _message(exc: BaseException) -> str:
    return str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)


def _journal_entry(line: bytes) -> dict:
    """One journal line as {"seq", "op", "args"}; ValueError says what is wrong with it."""
    try:
        entry = json.loads(line.decode("utf-8"))
    except UnicodeDecodeError:
        raise ValueError("not UTF-8 text") from None
    except (json.JSONDecodeError, RecursionError):
        raise ValueError("not valid JSON") from None
    if not isinstance(entry, dict):
        raise ValueError("not an object")
    if too_deep(entry, STATE_DEPTH):
        raise ValueError(f"nested more than {STATE_DEPTH} levels deep")
    seq, op, args = entry.get("seq"), entry.get("op"), entry.get("args")
    if isinstance(seq, bool) or not isinstance(seq, int):
        raise ValueError('"seq" is missing or not an integer')
    if op not in OPS and op not in ("undo", "redo"):
        raise ValueError(f"unknown edit {op!r}")
    if not isinstance(args, dict):
        raise ValueError('"args" is missing or not an object')
    return entry


def replace_settings(library: Library, settings: dict | None) -> Library:
    from dataclasses import replace

    return replace(library, settings=dict(settings) if settings else None)
