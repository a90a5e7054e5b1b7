"""The field's format library: SLEAP ``.slp``, NWB (ndx-pose), Label Studio JSON, DeepLabCut
``.h5`` files, Ultralytics pose datasets and SLEAP analysis HDF5, through sleap-io (the
optional ``formats`` extra: ``pip install 'kfstudio[formats]'``).

The only module that imports sleap_io. In, a file becomes kfstudio's ``Poses`` (one person:
``track_name`` or ``instance`` picks one where the file has several); out, a Track becomes
sleap-io ``Labels`` that reference the video, so SLEAP's and sleap-io's readers open it with
every frame. Whatever sleap-io raises becomes a PosesFormatError naming the file.

Decided by measuring sleap-io 0.9.5 against kfstudio's own COCO and DeepLabCut readers and
writers (tests/test_sleap.py): those stay. sleap-io reads COCO only with the image files
beside it (``export --frames`` writes them) and DeepLabCut CSVs only in the labelled-data
layout (image paths as the index), while kfstudio's are per video frame (what a tracking
tool's predictions are); kfstudio's readers take both layouts of DeepLabCut, and its
DeepLabCut ``.h5`` reader goes through the same CSV reader, as does a DeepLabCut project
folder (``poses._read_dlc_project``: sleap-io reads no frame of one without the extracted
images). CVAT and OpenPose, which sleap-io does not read, stay too.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..model import PROVENANCE, Track
from .poses import Poses, PosesFormatError

# format -> what sleap-io calls it (None: read here)
READ_FORMATS = {"slp": "slp", "nwb": "nwb", "labelstudio": "labelstudio",
                "ultralytics": "ultralytics", "analysis-h5": "analysis_h5", "dlc-h5": None}
WRITE_FORMATS = ("slp", "nwb", "labelstudio")
SUFFIXES = {".slp": "slp", ".nwb": "nwb", ".h5": "h5"}


def _sio():
    try:
        import sleap_io
    except ImportError:
        raise PosesFormatError("SLEAP, NWB, Label Studio and DeepLabCut project files need "
                               "sleap-io: pip install 'kfstudio[formats]'") from None
    return sleap_io


def read_labels(path, fmt: str, n_frames: int | None = None, *, track_name: str | None = None,
                instance: int | None = None) -> Poses:
    """Poses of one person from a file sleap-io reads (see READ_FORMATS)."""
    path = Path(path)
    if fmt not in READ_FORMATS:
        raise PosesFormatError(f"{path}: unknown format {fmt!r}; choose from "
                               f"{list(READ_FORMATS)}")
    if fmt == "dlc-h5":
        return _read_dlc_h5(path, n_frames)
    _sio()  # a clear error here if sleap-io is absent
    if fmt in ("slp", "nwb", "analysis-h5"):
        _check_hdf5(path)
    args = (str(path), fmt, n_frames, track_name, instance)
    if fmt in ISOLATED:
        return _isolated(_read_here, args, path)
    return _read_here(*args)


def _read_here(path: str, fmt: str, n_frames, track_name, instance) -> Poses:
    sio = _sio()
    try:
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            labels = sio.load_file(path, format=READ_FORMATS[fmt])
    except Exception as exc:  # sleap-io's own errors are of many types: one line here
        raise PosesFormatError(f"{path}: not a readable {fmt} file ({type(exc).__name__}: "
                               f"{str(exc)[:200]})") from None
    if not hasattr(labels, "labeled_frames"):
        raise PosesFormatError(f"{path}: holds no labels ({type(labels).__name__})")
    poses = labels_to_poses(labels, f"{fmt} {Path(path).name}", n_frames,
                            track_name=track_name, instance=instance)
    # what sleap-io warned of (missing images, a renamed field) reaches the user as notes,
    # its libraries' deprecations do not
    poses.notes.extend(f"sleap-io: {w.message}" for w in said
                       if not issubclass(w.category, DeprecationWarning))
    return poses


# HDF5 files are read in a process of their own, with a time and a memory limit: a damaged
# or hostile file (a string whose declared length is 2^60) makes the HDF5 library read for
# minutes, or exhaust memory, inside a call nothing in this process can interrupt
ISOLATED = ("slp", "nwb", "analysis-h5")
READ_SECONDS = 120.0  # KFSTUDIO_READ_SECONDS changes it
READ_MEMORY = 4 << 30  # bytes of address space the reading process may take
_CONTEXT: list = []


def _context():
    import multiprocessing as mp

    if not _CONTEXT:
        try:  # forks from a clean server: fast, and safe in a process with threads
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(["kfstudio.io.sleap", "sleap_io"])
        except ValueError:  # no forkserver on this platform
            ctx = mp.get_context("spawn")
        _CONTEXT.append(ctx)
    return _CONTEXT[0]


def _child(conn, fn, args) -> None:
    import resource

    try:
        resource.setrlimit(resource.RLIMIT_AS, (READ_MEMORY, READ_MEMORY))
    except (ValueError, OSError):
        pass
    try:
        conn.send(("ok", fn(*args)))
    except PosesFormatError as exc:
        conn.send(("error", str(exc)))
    except MemoryError:
        conn.send(("error", f"{args[0]}: reading it needs more than {READ_MEMORY >> 30} GiB"))
    except Exception as exc:
        conn.send(("error", f"{args[0]}: not a readable file ({type(exc).__name__}: "
                            f"{str(exc)[:200]})"))
    finally:
        conn.close()


def _isolated(fn, args, path: Path):
    import os

    try:
        limit = float(os.environ.get("KFSTUDIO_READ_SECONDS", READ_SECONDS))
    except ValueError:
        limit = READ_SECONDS
    ctx = _context()
    here, there = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(there, fn, args), daemon=True)
    proc.start()
    there.close()
    try:
        if not here.poll(limit):
            raise PosesFormatError(f"{path}: still being read after {limit:g} s: refused as "
                                   "damaged (set KFSTUDIO_READ_SECONDS to wait longer)")
        try:
            kind, value = here.recv()
        except EOFError:
            raise PosesFormatError(f"{path}: the reader stopped while reading it (damaged, "
                                   "or more memory than allowed)") from None
    finally:
        here.close()
        if proc.is_alive():
            proc.kill()
        proc.join(timeout=5)
    if kind == "error":
        raise PosesFormatError(value)
    return value


HDF5_ELEMENTS_MAX = 50_000_000  # elements in one dataset of an HDF5 file we are given


def _check_hdf5(path: Path) -> None:
    """Refuse an HDF5 file whose datasets declare more than a pose file holds, before
    sleap-io reads them (a mutated header made it read for minutes, or run out of memory)."""
    from . import safe

    try:
        import h5py
    except ImportError:
        return  # sleap-io brings h5py: without it _sio() says what to install
    big: list[str] = []

    def visit(name, obj) -> None:
        if isinstance(obj, h5py.Dataset):
            n = int(obj.size or 0)
            if n > HDF5_ELEMENTS_MAX or n * obj.dtype.itemsize > safe.MEMBER_MAX:
                big.append(f"{name} declares {obj.shape}")

    try:
        with h5py.File(path, "r") as f:
            f.visititems(visit)
    except Exception as exc:
        raise PosesFormatError(f"{path}: not a readable HDF5 file ({type(exc).__name__}: "
                               f"{str(exc)[:200]})") from None
    if big:
        raise PosesFormatError(f"{path}: {big[0]}, more than a pose file holds (refused "
                               "before reading)")


def labels_to_poses(labels, source: str, n_frames: int | None = None, *,
                    track_name: str | None = None, instance: int | None = None) -> Poses:
    """One person of sleap-io ``Labels``: the frames of its first video, per frame the
    instance of ``track_name`` (else, with ``instance``, the k-th of the frame; else the
    first track's, or the frame's first instance), a user-labelled instance before a
    predicted one."""
    from . import safe

    if not labels.skeletons:
        raise PosesFormatError(f"{source}: no skeleton in the file")
    skeleton = labels.skeletons[0]
    names = tuple(skeleton.node_names)
    edges = tuple((names.index(a.name), names.index(b.name)) for a, b in skeleton.edges
                  if a.name in names and b.name in names)
    notes: list[str] = []
    video = labels.videos[0] if labels.videos else None
    # a video is its file: Label Studio's tasks come back as one video object each
    def same(v) -> bool:
        return v is video or (video is not None and v is not None
                              and str(v.filename) == str(video.filename))

    others = {str(v.filename) for v in labels.videos if not same(v)}
    if others:
        notes.append(f"{len(others) + 1} videos in the file; the first was read")
    tracks = [t.name for t in labels.tracks]
    if track_name is not None and track_name not in tracks:
        raise PosesFormatError(f"{source}: no track named {track_name!r}; the file has "
                               f"{tracks or 'no tracks'}")
    if track_name is None and instance is None and len(tracks) > 1:
        track_name = tracks[0]
        notes.append(f"{len(tracks)} tracks ({', '.join(tracks[:6])}); {track_name!r} was "
                     "read (choose with --track-name)")
    frames = [lf for lf in labels.labeled_frames if video is None or same(lf.video)]
    last = max((int(lf.frame_idx) for lf in frames), default=-1)
    n = last + 1 if n_frames is None else n_frames
    if n * max(len(names), 1) > safe.cells_max():
        raise PosesFormatError(f"{source}: frame {last} with {len(names)} joints asks for more "
                               f"than {safe.cells_max():,} frame joints")
    joints = np.zeros((n, len(names), 4))
    beyond = 0
    for lf in frames:
        f = int(lf.frame_idx)
        chosen = _pick(lf.instances, track_name, instance)
        if chosen is None:
            continue
        if not 0 <= f < n:
            beyond += 1
            continue
        joints[f] = _points(chosen, len(names))
    if beyond:
        notes.append(f"{beyond} frames outside the video's 0..{n - 1} left out")
    if not np.isfinite(joints).all() or np.abs(joints[..., :2]).max(initial=0) > safe.COORD_MAX:
        raise PosesFormatError(f"{source}: holds coordinates that are not finite or beyond "
                               f"{safe.COORD_MAX:g} px")
    return Poses(names, joints, edges, source, notes)


def _pick(instances, track_name, index):
    if track_name is not None:
        instances = [i for i in instances if i.track is not None and i.track.name == track_name]
    if index is not None:
        return instances[index] if 0 <= index < len(instances) else None
    if not instances:
        return None
    user = [i for i in instances if not hasattr(i, "score")]
    if user:
        return user[0]
    return max(instances, key=lambda i: float(getattr(i, "score", 0.0) or 0.0))


def _points(inst, n: int) -> np.ndarray:
    """(n, 4) x, y, visible, confidence of one sleap-io instance (NaN points are unseen)."""
    if hasattr(inst, "score"):
        arr = np.asarray(inst.numpy(scores=True), np.float64)
        xy, conf = arr[:, :2], np.nan_to_num(arr[:, 2], nan=0.0)
    else:
        xy = np.asarray(inst.numpy(), np.float64)
        conf = np.ones(len(xy))
    seen = np.isfinite(xy).all(axis=1)
    out = np.zeros((n, 4))
    m = min(n, len(xy))
    out[:m, :2] = np.where(seen[:m, None], xy[:m], 0.0)
    out[:m, 2] = seen[:m]
    out[:m, 3] = np.where(seen[:m], conf[:m], 0.0)
    return out


def _read_dlc_h5(path: Path, n_frames: int | None) -> Poses:
    """A DeepLabCut ``.h5`` (a pandas table with DeepLabCut's column levels), read as the CSV
    pandas writes of it, by kfstudio's DeepLabCut reader."""
    from . import safe
    from .poses import read_poses

    if path.stat().st_size > safe.MEMBER_MAX:
        raise PosesFormatError(f"{path}: larger than the {safe.MEMBER_MAX} bytes allowed")
    try:
        import pandas as pd

        frame = pd.read_hdf(path)
        text = frame.to_csv()
    except ImportError:
        raise PosesFormatError("DeepLabCut .h5 files need pandas and tables: pip install "
                               "'kfstudio[formats]'") from None
    except Exception as exc:
        raise PosesFormatError(f"{path}: not a readable DeepLabCut .h5 file "
                               f"({type(exc).__name__}: {str(exc)[:200]})") from None
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        csv_path = Path(tmp) / (path.stem + ".csv")
        csv_path.write_text(text, encoding="utf-8")
        poses = read_poses(csv_path, "dlc", n_frames)
    return Poses(poses.names, poses.joints, poses.edges, f"DeepLabCut {path.name}",
                 poses.notes)


# -- writing ------------------------------------------------------------------------------------
def track_to_labels(track: Track, video_path: str | None = None, track_name: str = "person",
                    user_instances: bool = True):
    """sleap-io ``Labels`` of a track: one instance per frame, a user instance where every
    seen joint is a key frame's or the user's, a predicted one (with the joints'
    confidences) elsewhere; unseen joints are NaN. The video is referenced by its path
    (opened when it exists, so that readers see every frame). ``user_instances`` False:
    every instance a predicted one (NWB's PoseEstimation: sleap-io 0.9.5 writes a mix of
    the two with timestamps that do not match its frames)."""
    sio = _sio()
    sk = track.skeleton
    skeleton = sio.Skeleton(list(sk.joints), edges=[(sk.joints[a], sk.joints[b])
                                                    for a, b in sk.edges], name="kfstudio")
    path = str(video_path or track.video)
    try:
        video = sio.Video.from_filename(path) if Path(path).is_file() else \
            sio.Video(filename=path, open_backend=False)
    except Exception:
        video = sio.Video(filename=path, open_backend=False)
    person = sio.Track(track_name)
    trusted = {PROVENANCE.index("keyframe"), PROVENANCE.index("user")}
    frames = []
    for f in range(track.n_frames):
        j = np.asarray(track.joints[f], np.float64)
        seen = j[:, 2] > 0
        if not seen.any():
            continue
        xy = np.where(seen[:, None], j[:, :2], np.nan)
        if user_instances and all(int(p) in trusted for p, s in
                                  zip(track.provenance[f], seen, strict=True) if s):
            inst = sio.Instance.from_numpy(xy, skeleton=skeleton, track=person)
        else:
            conf = np.where(seen, j[:, 3], 0.0)
            inst = sio.PredictedInstance.from_numpy(np.column_stack([xy, conf]),
                                                    skeleton=skeleton, track=person,
                                                    score=float(conf[seen].mean()))
        frames.append(sio.LabeledFrame(video=video, frame_idx=f, instances=[inst]))
    return sio.Labels(labeled_frames=frames, videos=[video], skeletons=[skeleton],
                      tracks=[person])


def write_labels(track: Track, fmt: str, path, video_path: str | None = None) -> None:
    """Write a track as ``fmt`` (WRITE_FORMATS) by sleap-io, atomically."""
    from .atomic import atomic_path

    if fmt not in WRITE_FORMATS:
        raise ValueError(f"unknown format {fmt!r}; sleap-io writes {list(WRITE_FORMATS)}")
    sio = _sio()
    labels = track_to_labels(track, video_path, user_instances=fmt != "nwb")
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # pynwb's own fields, not ours
        tmp.unlink()  # the writers create the file themselves
        if fmt == "slp":
            sio.save_slp(labels, str(tmp), verbose=False)
        elif fmt == "nwb":
            sio.save_nwb(labels, str(tmp), nwb_format="predictions")
        else:
            sio.save_labelstudio(labels, str(tmp))
