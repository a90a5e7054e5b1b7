"""The studio's named edits and what a project state must be.

Every change a user makes in the studio is one of these operations, by name (``OPS``): a
function of the session and a copy of its state (a JSON-able dict of key-frame specs,
per-joint corrections and regions) that changes that copy in place, or raises ValueError
(``EditRefused`` for the user) and changes nothing that counts. ``session.Session``
applies them under its lock, journals them and keeps the undo history; ``check_state``
says whether a state (an edit's result, a snapshot read from disk) is well-formed.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..io import safe
from ..io.library import read_library
from ..io.skeleton import skeleton_from_spec, skeleton_to_spec
from ..model import Skeleton
from .keyframes import imported_path

if TYPE_CHECKING:
    from .session import Session

HALVES = ("upper", "lower", "whole")


class EditRefused(ValueError):
    """An edit that cannot be applied to the current state (nothing changed, nothing
    journaled); the message says why, for the user."""


def check_state(st, skeleton: Skeleton, frames=None) -> None:
    """ValueError unless ``st`` is a well-formed project state (types, finite numbers,
    joints per skeleton, imported libraries inside the project). With ``frames``, only those
    frames' corrections and regions are checked (besides every key frame)."""
    err = ValueError
    if not isinstance(st, dict):
        raise err("the state must be an object")
    if not isinstance(st.get("keyframes"), list) or not isinstance(st.get("corrections"), dict):
        raise err('the state needs "keyframes" (a list) and "corrections" (an object)')
    n = len(skeleton.joints)
    names = set()
    for i, k in enumerate(st["keyframes"]):
        at = f"key frame {i}"
        if not isinstance(k, dict):
            raise err(f"{at}: not an object")
        name = safe.text(k.get("name"), err, at, "name")
        if name in names:
            raise err(f"{at}: the name {name!r} is used twice")
        names.add(name)
        if k.get("half") not in HALVES:
            raise err(f"{at}: half must be one of {HALVES}")
        safe.integer(k.get("frame"), err, at, "frame", -1, safe.FRAMES_MAX)
        joints = safe.finite_array(k.get("joints"), err, at, "joints", tail=(3,))
        if len(joints) != n:
            raise err(f"{at}: {len(joints)} joints, the skeleton has {n}")
        if k.get("box") is not None:
            safe.box(k["box"], err, at)
        safe.finite_array(k.get("silhouette", []) or np.zeros((0, 2)), err, at, "silhouette",
                          tail=(2,))
        if not isinstance(k.get("closed", False), bool):
            raise err(f"{at}: closed must be true or false")
        safe.finite_array(k.get("erase", []) or np.zeros((0, 4)), err, at, "erase",
                          tail=(4,))
        imp = k.get("imported")
        if imp is not None:
            if not isinstance(imp, dict):
                raise err(f"{at}: imported must be an object")
            imported_path(Path("."), imp.get("file"))
            safe.text(imp.get("name"), err, at, "imported name")
        if "source" in k:
            safe.text(k["source"], err, at, "source", empty=True)
        marked = k.get("unconfirmed", [])
        if not isinstance(marked, list) or any(
                isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < n for j in marked):
            raise err(f"{at}: unconfirmed must list joint indices 0..{n - 1}")
    corrections = st["corrections"]
    if frames is not None:
        corrections = {str(f): corrections[str(f)] for f in frames
                       if isinstance(f, int) and str(f) in corrections}
    for f, c in corrections.items():
        at = f"correction of frame {f}"
        if not (isinstance(f, str) and f.isdigit()) or not isinstance(c, dict):
            raise err(f"{at}: must map a frame number to joints")
        safe.integer(int(f), err, at, "frame", 0, safe.FRAMES_MAX)
        for j, v in c.items():
            if not (isinstance(j, str) and j.isdigit() and int(j) < n):
                raise err(f"{at}: joint {j!r} is not one of 0..{n - 1}")
            safe.finite_array([v], err, at, "joint", tail=(3,))
    regions = st.get("regions", {})
    if not isinstance(regions, dict):
        raise err('"regions" must be an object')
    if frames is not None:
        regions = {str(f): regions[str(f)] for f in frames
                   if isinstance(f, int) and str(f) in regions}
    for f, b in regions.items():
        if not (isinstance(f, str) and f.isdigit()):
            raise err(f"region of frame {f!r}: must be keyed by a frame number")
        safe.box(b, err, f"region of frame {f}")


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
                    joints=None, unconfirmed=()) -> None:
    """A key frame of this video; ``unconfirmed``: indices of joints copied from the track,
    shown as unconfirmed until placed, moved or confirmed (``op_confirm_joints``)."""
    if half not in HALVES:
        raise ValueError(f"half must be one of {HALVES}, got {half!r}")
    joints = joints or _joints(s.skeleton_in(st))
    n = len(s.skeleton_in(st).joints)
    spec = {"name": _unique(st, name), "half": half, "frame": int(frame), "joints": joints,
            "box": None, "silhouette": [], "closed": False, "erase": [], "imported": None}
    marked = sorted({int(j) for j in unconfirmed if 0 <= int(j) < n})
    if marked:
        spec["unconfirmed"] = marked
    st["keyframes"].append(spec)


def _confirmed(k: dict, j: int) -> None:
    """Joint j of key frame k was placed, moved or confirmed by the user."""
    left = [i for i in k.get("unconfirmed", []) if i != j]
    if left:
        k["unconfirmed"] = left
    else:
        k.pop("unconfirmed", None)


def op_confirm_joints(s: Session, st: dict, name: str) -> None:
    """Every joint of a key frame taken as it is (the copied ones included)."""
    _find(st, name).pop("unconfirmed", None)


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


def _joint_index(s: Session, st: dict, joint) -> int:
    """``joint`` checked against the skeleton of the state being edited (``st``: not the
    session's live state, which applies drag previews through these very ops)."""
    return safe.integer(joint, ValueError, "edit", "joint", 0,
                        len(s.skeleton_in(st).joints) - 1)


# -- editing the skeleton: the points, their links and groups; joints of every key frame and
# correction follow (a new point starts unplaced, a removed one is dropped everywhere)
def _spec_of(s: Session, st: dict) -> dict:
    spec = skeleton_to_spec(s.skeleton_in(st))
    spec.pop("format"), spec.pop("format_version")
    return spec


def _remap(st: dict, keep: list[int], added: int = 0) -> None:
    """Key frames' joints and corrections after the skeleton's joints became ``keep`` (old
    indices, in order) plus ``added`` new ones at the end."""
    new_of = {old: new for new, old in enumerate(keep)}
    for k in st["keyframes"]:
        k["joints"] = [k["joints"][i] for i in keep] + [[0.0, 0.0, 0.0]] * added
        if "unconfirmed" in k:
            k["unconfirmed"] = [new_of[j] for j in k["unconfirmed"] if j in new_of]
            if not k["unconfirmed"]:
                del k["unconfirmed"]
    for f, c in list(st["corrections"].items()):
        moved = {str(new_of[int(j)]): v for j, v in c.items() if int(j) in new_of}
        if moved:
            st["corrections"][f] = moved
        else:
            del st["corrections"][f]


def _name(value) -> str:
    if not isinstance(value, str) or not re.fullmatch(r"[A-Za-z0-9_.\- ]{1,40}", value.strip()):
        raise ValueError(f"a joint name must be 1-40 letters, digits, spaces, _ . or -, got "
                         f"{value!r}")
    return value.strip()


def op_add_joint(s: Session, st: dict, name: str, parent: str | None = None,
                 group: str = "upper") -> None:
    spec = _spec_of(s, st)
    name = _name(name)
    if name in spec["joints"]:
        raise ValueError(f"there is already a joint named {name!r}")
    if parent is not None and parent not in spec["joints"]:
        raise ValueError(f"no joint named {parent!r} to link to")
    if group not in ("upper", "lower"):
        raise ValueError(f"group must be upper or lower, got {group!r}")
    n = len(spec["joints"])
    spec["joints"].append(name)
    spec[group].append(name)
    if parent is not None:
        spec["edges"].append([parent, name])
        spec["parents"][name] = parent
    st["skeleton"] = skeleton_spec_checked(spec)
    _remap(st, list(range(n)), added=1)


def op_rename_joint(s: Session, st: dict, name: str, new_name: str) -> None:
    spec = _spec_of(s, st)
    new_name = _name(new_name)
    if name not in spec["joints"]:
        raise ValueError(f"no joint named {name!r}")
    if new_name != name and new_name in spec["joints"]:
        raise ValueError(f"there is already a joint named {new_name!r}")
    def r(n):
        return new_name if n == name else n

    spec["joints"] = [r(n) for n in spec["joints"]]
    spec["edges"] = [[r(a), r(b)] for a, b in spec["edges"]]
    spec["parents"] = {r(c): r(p) for c, p in spec["parents"].items()}
    spec["upper"], spec["lower"] = [r(n) for n in spec["upper"]], [r(n) for n in spec["lower"]]
    spec["mirror"] = {r(a): r(b) for a, b in spec["mirror"].items()}
    st["skeleton"] = skeleton_spec_checked(spec)


def op_remove_joint(s: Session, st: dict, name: str) -> None:
    spec = _spec_of(s, st)
    if name not in spec["joints"]:
        raise ValueError(f"no joint named {name!r}")
    if len(spec["joints"]) <= 2:
        raise ValueError("a skeleton needs at least two joints")
    keep = [i for i, n in enumerate(spec["joints"]) if n != name]
    parent = spec["parents"].get(name)
    spec["joints"] = [n for n in spec["joints"] if n != name]
    spec["edges"] = [e for e in spec["edges"] if name not in e]
    spec["parents"] = {c: (parent if p == name else p) for c, p in spec["parents"].items()
                       if c != name and (p != name or parent is not None)}
    for g in ("upper", "lower"):
        spec[g] = [n for n in spec[g] if n != name]
    spec["mirror"] = {a: b for a, b in spec["mirror"].items() if name not in (a, b)}
    st["skeleton"] = skeleton_spec_checked(spec)
    _remap(st, keep)


def op_link_joints(s: Session, st: dict, a: str, b: str, linked: bool = True) -> None:
    """Draw (or, with ``linked`` False, remove) the line between joints a and b."""
    spec = _spec_of(s, st)
    for n in (a, b):
        if n not in spec["joints"]:
            raise ValueError(f"no joint named {n!r}")
    if a == b:
        raise ValueError("a joint cannot be linked to itself")
    edges = [e for e in spec["edges"] if set(e) != {a, b}]
    if linked:
        edges.append([a, b])
    spec["edges"] = edges
    st["skeleton"] = skeleton_spec_checked(spec)


def skeleton_spec_checked(spec: dict) -> dict:
    skeleton_from_spec(spec)  # a ValueError names what is wrong
    return spec


def op_set_joint(s: Session, st: dict, name: str, joint: int, x: float, y: float,
                 visible: float = 1.0) -> None:
    k, j = _find(st, name), _joint_index(s, st, joint)
    k["joints"][j] = [float(x), float(y), float(visible)]
    _confirmed(k, j)


def op_toggle_visible(s: Session, st: dict, name: str, joint: int) -> None:
    k, j = _find(st, name), _joint_index(s, st, joint)
    k["joints"][j][2] = 0.0 if k["joints"][j][2] > 0 else 1.0
    _confirmed(k, j)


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
    frame = safe.integer(frame, ValueError, "edit", "frame", 0, safe.FRAMES_MAX)
    st["corrections"].setdefault(str(frame), {})[str(_joint_index(s, st, joint))] = [
        float(x), float(y), float(visible)]


def keyframes_at(st: dict, video, frame: int) -> list[dict]:
    """The key frames of state ``st`` made from ``frame`` of ``video`` (an imported one only
    where it came from this video)."""
    here = Path(video).name
    return [k for k in st["keyframes"] if k["frame"] == frame
            and (not k.get("imported") or k.get("source") == here)]


def op_swap_sides(s: Session, st: dict, frame: int, shown=None, seen=None) -> None:
    """Left and right swapped at a frame, one undo step: on a key frame its joints (with
    which are unconfirmed); elsewhere ``shown`` (J, 3), the frame's joints as the studio
    shows them, become corrections with every joint that has another side (the skeleton's
    mirror) at that side's place, where both sides are ``seen`` (J,: estimated at all).
    For another person's video, whose exemplar was filmed from the other side (a front
    view's left arm lies where a back view's right arm does): the sides in one key; the
    precision still takes a drag where a joint is off (docs/studio.md counts it)."""
    frame = safe.integer(frame, ValueError, "edit", "frame", 0, safe.FRAMES_MAX)
    sk = s.skeleton_in(st)
    mirror = np.asarray(sk.mirror, np.int64)
    sided = np.flatnonzero(mirror != np.arange(len(mirror)))
    if not len(sided):
        raise EditRefused("the skeleton has no left and right joints to swap")
    own = keyframes_at(st, s.video, frame)
    for k in own:  # an upper and a lower key frame may share the frame
        joints = [list(map(float, v)) for v in k["joints"]]
        k["joints"] = [joints[int(mirror[j])] for j in range(len(joints))]
        if k.get("unconfirmed"):
            k["unconfirmed"] = sorted(int(mirror[j]) for j in k["unconfirmed"])
    if own:
        return
    if shown is None:
        raise EditRefused(f"frame {frame} is no key frame: give the joints it shows")
    shown = np.asarray(shown, np.float64)
    seen = np.ones(len(shown), bool) if seen is None else np.asarray(seen, bool)
    if shown.shape != (len(mirror), 3) or seen.shape != (len(mirror),):
        raise EditRefused(f"the frame's joints must be ({len(mirror)}, 3) with one seen flag "
                          f"each, got {shown.shape} and {seen.shape}")
    if not np.isfinite(shown).all():
        raise EditRefused("the frame's joints must be finite")
    pairs = [j for j in sided if seen[j] and seen[mirror[j]]]
    if not pairs:
        raise EditRefused(f"frame {frame} has no left and right joint both estimated")
    fixed = st["corrections"].setdefault(str(frame), {})
    for j in pairs:
        fixed[str(int(j))] = [float(v) for v in shown[mirror[j]]]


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
    lib = read_library(imported_path(s.project, file))
    for n in names:
        k = lib.get(n)
        st["keyframes"].append({"name": _unique(st, n), "half": k.half, "frame": int(k.frame),
                                "joints": k.joints.tolist(), "box": list(map(float, k.box)),
                                "silhouette": [], "closed": False, "erase": [],
                                "source": Path(k.source).name,
                                "imported": {"file": file, "name": n}})


def op_adapt_keyframes(s: Session, st: dict, items) -> None:
    """Key frames of another video made this video's (``kfstudio.adapt``): each item names
    the key frame it replaces and gives its frame, half and joints here, all unconfirmed;
    one undo step brings the library's back."""
    if not isinstance(items, list) or not items:
        raise ValueError("adapting needs at least one key frame")
    for item in items:
        if not isinstance(item, dict):
            raise ValueError("each adapted key frame must be an object")
        old = _find(st, item.get("replaces"))
        st["keyframes"].remove(old)
        joints = [list(map(float, j)) for j in item["joints"]]
        op_add_keyframe(s, st, int(item["frame"]), old["name"], old["half"], joints,
                        [j for j, v in enumerate(joints) if v[2] > 0])


def op_promote(s: Session, st: dict, frame: int, name: str, half: str, joints,
               unconfirmed=()) -> None:
    op_add_keyframe(s, st, frame, name, half, [list(map(float, j)) for j in joints],
                    unconfirmed)
    st["corrections"].pop(str(int(frame)), None)


OPS = {name[3:]: fn for name, fn in globals().items() if name.startswith("op_")}


def as_array(joints) -> np.ndarray:
    return np.asarray(joints, dtype=np.float64).reshape(-1, 3)
