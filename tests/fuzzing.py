"""Fuzzing every loader: valid seed files, mutations at the byte, zip, array and JSON-value
level, and an oracle that accepts only success or the format's own error.

Used by tests/test_fuzz.py (a bounded run) and benchmarks/fuzz_loaders.py (the long run).
"""

from __future__ import annotations

import io
import json
import os
import random
import shutil
import struct
import traceback
import zipfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kfstudio.io.boxes import BoxesFormatError, read_boxes
from kfstudio.io.library import LibraryFormatError, read_library
from kfstudio.io.params import ParamsFormatError, read_params, write_params
from kfstudio.io.poses import PosesFormatError, read_poses
from kfstudio.io.skeleton import SkeletonFormatError, read_skeleton, write_skeleton
from kfstudio.io.track import TrackFormatError, read_track, write_track
from kfstudio.io.truth import (
    Truth,
    TruthFormatError,
    read_masks,
    read_truth,
    write_masks,
    write_truth,
)
from kfstudio.model import Skeleton, Track
from kfstudio.studio.session import ProjectFormatError, Session
from kfstudio.track.config import LocaliseConfig

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "library_v1.kfl"
# an HDF5 file still being read after this is refused (io.sleap reads them in a process of
# their own): a hang the fuzzer finds ends here instead of stalling the run
os.environ.setdefault("KFSTUDIO_READ_SECONDS", "8")

# values a field should never hold, or only at its edge
NASTY = [float("nan"), float("inf"), -float("inf"), -1, 0, 1, 2**62, -(2**62), 1e30, -1e30,
         1e308, 0.5, -0.0, "", "x", "../../../../etc/passwd", None, True, False, [], {},
         [[[[[[[[[[]]]]]]]]]], "é" * 3, [0, 0], [1e30, 1e30, 1e30], {"a": 1}]


@dataclass
class Loader:
    name: str
    suffix: str                  # file name the seed is written to
    error: type[Exception]
    seeds: list[bytes]
    zip: bool                    # whether zip-level mutations apply
    load: object                 # load(path) -> anything


def _track_bytes(tmp: Path) -> bytes:
    sk = Skeleton.person()
    n, j = 5, len(sk.joints)
    rng = np.random.default_rng(0)
    joints = np.concatenate([rng.uniform(0, 300, (n, j, 2)), np.ones((n, j, 2))], axis=2)
    t = Track(sk, 25.0, "clip.mp4", ("a", "b"), ("upper", "lower"),
              np.zeros((n, 2), np.int32), rng.uniform(0, 1, (n, 2)).astype(np.float32),
              joints.astype(np.float32), np.full((n, j), 2, np.uint8),
              {"width": 320, "height": 240, "boxes": [[1.0, 2.0, 30.0, 40.0]] * n})
    write_track(tmp / "t.kft", t)
    return (tmp / "t.kft").read_bytes()


def _truth_bytes(tmp: Path) -> bytes:
    n = 3
    joints = np.zeros((n, 3, 3))
    joints[..., :2] = np.arange(n * 3 * 2).reshape(n, 3, 2)
    joints[..., 2] = 2
    t = Truth(25.0, 64, 48, ("a", "b", "c"), ((0, 1), (1, 2)), joints,
              np.tile([1.0, 2.0, 30.0, 40.0], (n, 1)), ((1, "start"),))
    write_truth(tmp / "truth.json", t)
    return (tmp / "truth.json").read_bytes()


def _masks_bytes(tmp: Path) -> bytes:
    write_masks(tmp / "m.npz", np.random.default_rng(0).uniform(size=(2, 5, 11)) > 0.5)
    return (tmp / "m.npz").read_bytes()


def _params_bytes(tmp: Path) -> bytes:
    write_params(tmp / "p.json", LocaliseConfig(link_sigma={"r_wrist": 0.3}), {"from": "fuzz"})
    return (tmp / "p.json").read_bytes()


def _project_bytes() -> bytes:
    """A project as one JSON document {"project": ..., "journal": [lines]}: the fuzzer
    mutates either part, the loader writes both files and opens the project."""
    sk = Skeleton.person()
    j0 = [[float(i), float(2 * i), 1.0] for i in range(len(sk.joints))]
    state = {"video": "clip.mp4", "keyframes": [
        {"name": "k", "half": "upper", "frame": 3, "joints": j0, "box": [1.0, 2.0, 50.0, 90.0],
         "silhouette": [[1.0, 1.0], [5.0, 1.0], [5.0, 5.0]], "closed": True,
         "erase": [[0.0, 0.0, 2.0, 2.0]], "imported": None}],
        "corrections": {"7": {"6": [5.5, 6.5, 1.0]}}, "regions": {"9": [1.0, 1.0, 40.0, 60.0]}}
    project = {"format": "kfstudio-project", "format_version": 1, "seq": 2, "state": state,
               "undo": [{"video": "clip.mp4", "keyframes": [], "corrections": {}}], "redo": []}
    journal = [{"seq": 3, "op": "set_joint", "args": {"name": "k", "joint": 1, "x": 3.0,
                                                      "y": 4.0}},
               {"seq": 4, "op": "correct_joint", "args": {"frame": 8, "joint": 2, "x": 1.0,
                                                          "y": 2.0}},
               {"seq": 5, "op": "undo", "args": {}},
               {"seq": 6, "op": "import_keyframes", "args": {"file": "abc.kfl",
                                                             "names": ["a"]}}]
    return _wrap(json.dumps(project).encode(),
                 "".join(json.dumps(e) + "\n" for e in journal).encode())


def _skeleton_bytes(tmp: Path) -> bytes:
    write_skeleton(tmp / "s.json", Skeleton.person())
    return (tmp / "s.json").read_bytes()


POSE_JOINTS = ("nose", "l_wrist", "r_wrist")


def _coco_bytes() -> bytes:
    return json.dumps({
        "images": [{"id": 1, "file_name": "frame_000000.png", "frame_index": 0},
                   {"id": 2, "file_name": "frame_000004.png", "frame_index": 4}],
        "categories": [{"id": 1, "name": "person", "keypoints": list(POSE_JOINTS),
                        "skeleton": [[1, 2], [1, 3]]}],
        "annotations": [{"id": 1, "image_id": 1, "category_id": 1,
                         "keypoints": [10, 20, 2, 30, 40, 2, 50, 60, 1]},
                        {"id": 2, "image_id": 2, "category_id": 1,
                         "keypoints": [11, 21, 2, 31, 41, 0, 51, 61, 2]}]}).encode()


def _cvat_bytes() -> bytes:
    points = "".join(
        f'<skeleton frame="{f}" keyframe="1" outside="0" occluded="0">'
        + "".join(f'<points label="{n}" outside="0" occluded="0" points="{10 + f},{20 + i}"/>'
                  for i, n in enumerate(POSE_JOINTS)) + "</skeleton>" for f in (0, 3))
    labels = "".join(f"<label><name>{n}</name><type>points</type><parent>person</parent>"
                     "</label>" for n in POSE_JOINTS)
    return ('<?xml version="1.0" encoding="utf-8"?><annotations><version>1.1</version><meta>'
            '<task><labels><label><name>person</name><type>skeleton</type></label>'
            f"{labels}</labels></task></meta>"
            f'<track id="0" label="person">{points}</track></annotations>').encode()


def _dlc_bytes() -> bytes:
    parts = [n for n in POSE_JOINTS[:2] for _ in (0, 1, 2)]
    head = ["scorer"] + ["me"] * 6, ["bodyparts", *parts], ["coords"] + ["x", "y", "likelihood"] * 2
    rows = [",".join(h) for h in head]
    rows += [f"{f},{10 + f},20,0.9,30,40,0.8" for f in range(4)]
    return ("\n".join(rows) + "\n").encode()


def _openpose_bytes() -> bytes:
    kp = [float(v) for i in range(25) for v in (10 + i, 20 + i, 0.9)]
    return json.dumps({"version": 1.3, "people": [{"pose_keypoints_2d": kp}]}).encode()


def _sleap_bytes(tmp: Path, fmt: str, name: str) -> bytes:
    """A small file of a person track that sleap-io writes (SLEAP's HDF5, NWB, Label
    Studio JSON); empty when sleap-io is absent."""
    try:
        import sleap_io  # noqa: F401

        from kfstudio.io.sleap import write_labels
    except ImportError:
        return b""
    _track_bytes(tmp)  # writes t.kft
    write_labels(read_track(tmp / "t.kft"), fmt, tmp / name, video_path="clip.mp4")
    return (tmp / name).read_bytes()


def _load_openpose(path: Path):
    folder = path.with_suffix(".d")
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir()
    (folder / "clip_000000000000_keypoints.json").write_bytes(path.read_bytes())
    (folder / "clip_000000000001_keypoints.json").write_bytes(_openpose_bytes())
    return read_poses(folder, "openpose")


def _wrap(project: bytes, journal: bytes) -> bytes:
    """The fuzzer's own container of a project's two files (kept valid by the mutations)."""
    return json.dumps({"project": project.decode("latin-1"),
                       "journal": journal.decode("latin-1")}).encode()


def _load_project(path: Path):
    doc = json.loads(path.read_bytes())
    folder = path.with_suffix(".proj")
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir()
    (folder / "project.json").write_bytes(doc["project"].encode("latin-1"))
    (folder / "journal.jsonl").write_bytes(doc["journal"].encode("latin-1"))
    s = Session(folder / "clip.mp4", folder)
    try:
        s.edit("correct_joint", frame=1, joint=0, x=1.0, y=1.0)  # the project stays usable
        s.undo()
        return s.state
    finally:
        s.close()


def loaders(tmp: Path) -> list[Loader]:
    tmp.mkdir(parents=True, exist_ok=True)
    csv = b"frame,x0,y0,x1,y1\n0,1,2,30,40\n5,2.5,3,31,41\n"
    coco = json.dumps({"images": [{"id": 1, "frame_index": 0}, {"id": 2, "frame_index": 4}],
                       "annotations": [{"image_id": 1, "bbox": [1, 2, 30, 40]},
                                       {"image_id": 2, "bbox": [3, 4, 30, 40]}]}).encode()
    return [
        Loader("library", ".kfl", LibraryFormatError, [FIXTURE.read_bytes()], True,
               read_library),
        Loader("track", ".kft", TrackFormatError, [_track_bytes(tmp)], True, read_track),
        Loader("truth", ".json", TruthFormatError, [_truth_bytes(tmp)], False, read_truth),
        Loader("masks", ".npz", TruthFormatError, [_masks_bytes(tmp)], True, read_masks),
        Loader("params", ".json", ParamsFormatError, [_params_bytes(tmp)], False, read_params),
        Loader("boxes", ".csv", BoxesFormatError, [csv, coco], False, read_boxes),
        Loader("project", ".pjson", ProjectFormatError, [_project_bytes()], False,
               _load_project),
        Loader("skeleton", ".json", SkeletonFormatError, [_skeleton_bytes(tmp)], False,
               read_skeleton),
        Loader("coco", ".json", PosesFormatError, [_coco_bytes()], False,
               lambda p: read_poses(p, "coco")),
        Loader("cvat", ".xml", PosesFormatError, [_cvat_bytes()], False,
               lambda p: read_poses(p, "cvat")),
        Loader("dlc", ".csv", PosesFormatError, [_dlc_bytes()], False,
               lambda p: read_poses(p, "dlc")),
        Loader("openpose", ".json", PosesFormatError, [_openpose_bytes()], False,
               _load_openpose),
    ] + [Loader(fmt, suffix, PosesFormatError, [seed], False,
                lambda p, f=fmt: read_poses(p, f))
         for fmt, suffix in (("slp", ".slp"), ("nwb", ".nwb"), ("labelstudio", ".json"))
         if (seed := _sleap_bytes(tmp, fmt, f"t{suffix}"))]


# -- mutations -------------------------------------------------------------------------------
def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.choice([1, 1, 2, 4, 16])):
        if not b:
            b = bytearray(rng.randbytes(8))
        k = rng.randrange(6)
        i = rng.randrange(len(b))
        if k == 0:
            b[i] ^= 1 << rng.randrange(8)
        elif k == 1:
            b[i] = rng.choice([0, 0xFF, 0x7F, 0x80, ord("9"), ord('"'), ord("["), ord("-")])
        elif k == 2:
            del b[i:i + rng.randrange(1, 64)]
        elif k == 3:
            b[i:i] = rng.randbytes(rng.randrange(1, 16))
        elif k == 4:
            b = b[:i]
        else:
            j = rng.randrange(len(b))
            b[i:i] = b[j:j + rng.randrange(1, 128)]
    return bytes(b)


def _json_paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _json_paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _json_paths(v, prefix + (i,))


def mutate_json_value(doc, rng: random.Random, value=None):
    """``doc`` with one node replaced by a nasty value (or ``value``), deleted, or its list
    shortened or repeated."""
    doc = json.loads(json.dumps(doc))
    paths = list(_json_paths(doc))[1:]
    if not paths:
        return rng.choice(NASTY) if value is None else value
    path = rng.choice(paths)
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    key = path[-1]
    k = rng.randrange(10)
    if k == 0:
        del parent[key]
    elif k == 1 and isinstance(parent[key], list) and parent[key]:
        parent[key] = parent[key][:-1] if rng.random() < 0.5 else parent[key] * 2
    elif k == 2 and isinstance(parent, dict):
        parent[rng.choice(["extra", "seq", "op", "args", "files", "skeleton", "meta"])] = \
            rng.choice(NASTY)
    else:
        parent[key] = rng.choice(NASTY) if value is None else value
    return doc


def _dumps(doc) -> bytes:
    return json.dumps(doc).encode()  # NaN and Infinity as JSON writes them by default


def mutate_member(name: str, data: bytes, rng: random.Random, value=None) -> bytes:
    if name.endswith(".json") or name.endswith(".pjson") or name.endswith(".csv"):
        try:
            return _dumps(mutate_json_value(json.loads(data), rng, value))
        except ValueError:
            return mutate_bytes(data, rng)
    if name.endswith(".npy") and rng.random() < 0.6:
        return mutate_npy(data, rng)
    return mutate_bytes(data, rng)


def mutate_npy(data: bytes, rng: random.Random) -> bytes:
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception:
        return mutate_bytes(data, rng)
    shape = rng.choice([(2**40,), (2**31, 2**31), (0,), (-1,), arr.shape[::-1],
                        (len(arr) + 1,) + arr.shape[1:], (1,) * 40])
    dtype = rng.choice(["<f8", "<i8", "|O", "<U4", "|V8", ">f4", "<c16", "|b1"])
    header = "{'descr': '{}', 'fortran_order': {}, 'shape': {}, }".replace("{}", "%s") % (
        dtype, rng.choice(["False", "True", "None", "1"]), shape)
    header = header.ljust(118) + "\n"
    raw = np.ascontiguousarray(arr).tobytes()
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + raw


def mutate_zip(data: bytes, rng: random.Random, value=None) -> bytes:
    """Rebuild the archive with one change the parser (not the CRC check) must survive."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as src:
            members = [(i, src.read(i)) for i in src.infolist()]
    except Exception:
        return mutate_bytes(data, rng)
    k = rng.randrange(10)
    idx = rng.randrange(len(members))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for n, (info, raw) in enumerate(members):
            name = info.filename
            if n == idx:
                if k == 0:
                    continue  # a member missing
                if k == 1:
                    name = rng.choice(["../../evil.json", "/abs/manifest.json",
                                       "a/../../b.npy", "C:\\x.npy"])
                elif k == 2:
                    raw = b""
                elif k in (3, 4, 5, 6, 7):
                    raw = mutate_member(name, raw, rng, value)
                elif k == 8:
                    raw = raw * 3
                elif k == 9 and name.endswith(".npz"):
                    raw = mutate_zip(raw, rng, value)
            dst.writestr(name, raw)
    blob = out.getvalue()
    if rng.random() < 0.15:
        blob = lie_about_sizes(blob, rng.choice([2**31, 2**32 - 1, 0, 1]))
    return blob


def lie_about_sizes(blob: bytes, size: int) -> bytes:
    """Rewrite every uncompressed size in the local and central headers to ``size``."""
    b = bytearray(blob)
    i = 0
    while (i := b.find(b"PK\x03\x04", i)) >= 0:
        b[i + 22:i + 26] = struct.pack("<I", size)
        i += 4
    i = 0
    while (i := b.find(b"PK\x01\x02", i)) >= 0:
        b[i + 24:i + 28] = struct.pack("<I", size)
        i += 4
    return bytes(b)


def mutate(loader: Loader, seed: bytes, rng: random.Random, value=None) -> bytes:
    if loader.zip and rng.random() < 0.7:
        return mutate_zip(seed, rng, value)
    if loader.name == "project":
        doc = json.loads(seed)
        project = doc["project"].encode("latin-1")
        lines = doc["journal"].encode("latin-1").split(b"\n")[:-1]
        if rng.random() < 0.5:
            project = mutate_member(".json", project, rng, value) if rng.random() < 0.7 \
                else mutate_bytes(project, rng)
        else:
            i = rng.randrange(len(lines))
            lines[i] = mutate_member(".json", lines[i], rng, value) if rng.random() < 0.6 \
                else mutate_bytes(lines[i], rng)
        journal = b"\n".join(lines) + (b"\n" if rng.random() < 0.7 else b"")
        return _wrap(project, journal)
    if rng.random() < 0.5:
        return mutate_member(loader.suffix if loader.suffix != ".csv" else ".bin", seed, rng,
                             value)
    return mutate_bytes(seed, rng)


def run_case(loader: Loader, data: bytes, path: Path) -> str | None:
    """None when the loader succeeded or raised its own error; otherwise the unexpected
    exception's name and the last frame of its traceback."""
    path.write_bytes(data)
    try:
        loader.load(path)
    except loader.error:
        return None
    except Exception as exc:  # the defect the fuzzer looks for
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        return f"{type(exc).__name__}: {str(exc)[:80]} at {Path(tb.filename).name}:{tb.lineno}"
    return None


def fuzz(loader: Loader, cases: int, tmp: Path, seed: int = 0,
         seconds: list | None = None) -> Counter:
    """Counts of unexpected exceptions over ``cases`` mutated inputs; ``seconds`` (a list)
    hears each case's time."""
    import time

    rng = random.Random(f"{loader.name}-{seed}")
    bad: Counter = Counter()
    path = tmp / f"case{loader.suffix}"
    for _ in range(cases):
        data = mutate(loader, rng.choice(loader.seeds), rng)
        t = time.perf_counter()
        problem = run_case(loader, data, path)
        if seconds is not None:
            seconds.append(time.perf_counter() - t)
        if problem:
            bad[problem] += 1
    return bad



def write_bomb(path: Path, members: dict[str, bytes], bomb: str, size: int,
               declare: int | None = None) -> None:
    """A zip whose member ``bomb`` inflates to ``size`` bytes of spaces (valid JSON padding)
    from a few MB, declaring ``declare`` bytes (default: the truth) in its headers; the other
    members are stored as given. Built from full-flush deflate blocks, so 2 GiB take about a
    second to make."""
    import zlib

    chunk = 16 << 20
    comp = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = comp.compress(b" " * chunk) + comp.flush(zlib.Z_FULL_FLUSH)
    reps, rest = divmod(size, chunk)
    tail_comp = zlib.compressobj(9, zlib.DEFLATED, -15)
    tail = tail_comp.compress(b" " * rest) + tail_comp.flush(zlib.Z_FINISH)
    data = block * reps + tail
    crc = 0
    ones = b" " * chunk
    for _ in range(reps):
        crc = zlib.crc32(ones, crc)
    crc = zlib.crc32(b" " * rest, crc)
    entries = [(name, 0, len(raw), len(raw), zlib.crc32(raw), raw)
               for name, raw in members.items()]
    entries.append((bomb, 8, len(data), size if declare is None else declare, crc, data))
    out = io.BytesIO()
    central = []
    for name, method, csize, usize, crc32, raw in entries:
        offset = out.tell()
        nb = name.encode()
        out.write(struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, method, 0, 0x21, crc32,
                              csize, usize, len(nb), 0) + nb + raw)
        central.append(struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, method, 0,
                                   0x21, crc32, csize, usize, len(nb), 0, 0, 0, 0, 0, offset)
                       + nb)
    start = out.tell()
    for c in central:
        out.write(c)
    end = out.tell()
    out.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(central), len(central),
                          end - start, start, 0))
    path.write_bytes(out.getvalue())
