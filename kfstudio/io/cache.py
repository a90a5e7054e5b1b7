"""On-disk cache of per-video results, so a re-run recomputes only what changed.

Layout: ``<cache dir>/<video key>/`` holds, per stage, ``regions-<hash>.npz`` (the region
per frame), ``quads-<hash>.npz`` (head and body quadrangles), ``kf-<hash>.npz`` (one key
frame against every frame: distances, own costs, joints, and the regions the frames were
matched in), ``chain-<hash>.npz`` (the chain pass: per frame its output and a digest of
its inputs), ``fuse-<hash>.npz`` (the fused joints) and, for the studio, ``hist-<hash>.npz``
(the frames' type histograms, ``HistogramStore``). The video key covers the path, size
and modification time; every stage's hash covers what changes its result, so editing one
key frame invalidates only its file and the frames whose inputs it changed.
The default folder is the per-user cache (``results_cache_dir``), never beside the input.

The cache is bounded: after every write, entries are removed least recently used first
(a read marks an entry used) until the whole folder is under its cap (``cache_max``:
CACHE_MAX_DEFAULT, ``KFSTUDIO_CACHE_MAX`` or ``--cache-max``, e.g. "500M", "2G"); the
entry just written is never removed. ``evicted()`` counts what this process removed, so
that a run can say so. ``kfstudio cache info|clear`` shows and empties the folder.
"""

from __future__ import annotations

import hashlib
import io
import os
import re
import sys
import threading
from pathlib import Path

import numpy as np

from ..model import Keyframe
from .atomic import write_bytes_atomic


def _user_dir(override: str, windows: tuple[str, str], mac: str, xdg: tuple[str, str]) -> Path:
    """``$override``, else the platform's folder: (env, default under home) on Windows and
    Linux (XDG), a folder under ~/Library on macOS; then kfstudio/."""
    if os.environ.get(override):
        return Path(os.environ[override])
    env, default = windows if sys.platform == "win32" else xdg
    if sys.platform == "darwin":
        return Path.home() / "Library" / mac / "kfstudio"
    return Path(os.environ.get(env) or Path.home() / default) / "kfstudio"


def user_cache_dir() -> Path:
    """kfstudio's per-user cache folder, by the platform's convention: $XDG_CACHE_HOME (or
    ~/.cache) on Linux, ~/Library/Caches on macOS, %LOCALAPPDATA% on Windows; then kfstudio/.
    ``KFSTUDIO_CACHE`` overrides it."""
    return _user_dir("KFSTUDIO_CACHE", ("LOCALAPPDATA", "AppData/Local"), "Caches",
                     ("XDG_CACHE_HOME", ".cache"))


def user_data_dir() -> Path:
    """kfstudio's per-user data folder (studio projects): $XDG_DATA_HOME (or
    ~/.local/share) on Linux, ~/Library/Application Support on macOS, %APPDATA% on Windows;
    then kfstudio/. ``KFSTUDIO_DATA`` overrides it."""
    return _user_dir("KFSTUDIO_DATA", ("APPDATA", "AppData/Roaming"), "Application Support",
                     ("XDG_DATA_HOME", ".local/share"))


def results_cache_dir() -> Path:
    """Where analysis results are cached unless ``--cache`` says otherwise."""
    return user_cache_dir() / "results"


CACHE_MAX_DEFAULT = 2 * 1024**3  # bytes
HISTOGRAM_SHARE = 0.5  # of the cap, the most one video's kept frame histograms take
_UNITS = {"": 1, "B": 1, "K": 1024, "KB": 1024, "M": 1024**2, "MB": 1024**2, "G": 1024**3,
          "GB": 1024**3, "T": 1024**4, "TB": 1024**4}
_LIMIT: list[int] = []  # set by set_cache_max (the --cache-max flag)
_EVICTED = {"files": 0, "bytes": 0}
_LOCK = threading.Lock()
ENTRY = re.compile(r"^[a-z]+-[0-9a-f]+\.npz$")  # a stage's file: <kind>-<hash>.npz


class CacheSettingError(ValueError):
    """A cache setting (``KFSTUDIO_CACHE_MAX``) that cannot be read."""


def parse_size(text: str) -> int:
    """Bytes in a size such as "2G", "500M", "1.5GB", "100000" (binary units)."""
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
    unit = m.group(2).upper() if m else ""
    if not m or unit not in _UNITS:
        raise ValueError(f"not a size: {text!r} (write it like 500M or 2G)")
    return int(float(m.group(1)) * _UNITS[unit])


def set_cache_max(limit: int | None) -> None:
    """The cache's cap in bytes for this process (None: back to the environment's)."""
    _LIMIT.clear()
    if limit is not None:
        if limit < 0:
            raise ValueError(f"the cache's cap must be >= 0, got {limit}")
        _LIMIT.append(int(limit))


def cache_max() -> int:
    """The cap in bytes: ``set_cache_max``, else ``KFSTUDIO_CACHE_MAX``, else 2 GB."""
    if _LIMIT:
        return _LIMIT[0]
    env = os.environ.get("KFSTUDIO_CACHE_MAX")
    if env:
        try:
            return parse_size(env)
        except ValueError as exc:
            raise CacheSettingError(f"KFSTUDIO_CACHE_MAX: {exc}") from None
    return CACHE_MAX_DEFAULT


def describe_size(n: int) -> str:
    """A size for people: 812 KB, 1.4 GB."""
    for unit, f in (("GB", 1024**3), ("MB", 1024**2), ("KB", 1024)):
        if n >= f:
            return f"{n / f:.1f} {unit}"
    return f"{n} B"


def eviction_note(before: tuple[int, int]) -> str | None:
    """One line when entries were removed since ``before`` (an ``evicted()``), else None."""
    files, freed = (a - b for a, b in zip(evicted(), before, strict=True))
    if not files:
        return None
    return (f"cache: removed {files} least recently used entries ({describe_size(freed)}) to "
            f"stay under its cap of {describe_size(cache_max())} (--cache-max or "
            "KFSTUDIO_CACHE_MAX)")


def evicted() -> tuple[int, int]:
    """(files, bytes) this process removed to keep caches under their cap, so far."""
    with _LOCK:
        return _EVICTED["files"], _EVICTED["bytes"]


def cache_entries(root) -> list[tuple[Path, int, float]]:
    """Every entry of a cache folder as (path, size, last use), oldest use first."""
    out = []
    root = Path(root)
    if not root.is_dir():
        return out
    for video in os.scandir(root):
        if not video.is_dir(follow_symlinks=False):
            continue
        for f in os.scandir(video.path):
            if f.is_file(follow_symlinks=False) and ENTRY.match(f.name):
                try:
                    st = f.stat(follow_symlinks=False)
                except FileNotFoundError:  # removed by another process meanwhile
                    continue
                out.append((Path(f.path), st.st_size, st.st_mtime))
    out.sort(key=lambda e: e[2])
    return out


def enforce_cap(root, cap: int, keep=()) -> tuple[int, int]:
    """Remove entries of ``root``, least recently used first, until it holds at most
    ``cap`` bytes (never the paths in ``keep``); (files, bytes) removed."""
    entries = cache_entries(root)
    total = sum(size for _, size, _ in entries)
    keep = {Path(k) for k in keep}
    files = freed = 0
    for path, size, _ in entries:
        if total <= cap:
            break
        if path in keep:
            continue
        try:
            path.unlink()
        except FileNotFoundError:  # another process removed it first
            pass
        total -= size
        files += 1
        freed += size
    _remove_emptied(entries)
    if files:
        with _LOCK:
            _EVICTED["files"] += files
            _EVICTED["bytes"] += freed
    return files, freed


def cache_info(root) -> dict:
    """What a cache folder holds: videos, entries, bytes (of which the studio's frame
    histograms), and the cap."""
    entries = cache_entries(root)
    return {"folder": str(root), "videos": len({p.parent for p, _, _ in entries}),
            "entries": len(entries), "bytes": sum(s for _, s, _ in entries),
            "histogram_bytes": sum(s for p, s, _ in entries if p.name.startswith("hist-")),
            "cap": cache_max()}


def clear_cache(root) -> tuple[int, int]:
    """Remove every entry of a cache folder (nothing else in it); (files, bytes) removed."""
    files = freed = 0
    entries = cache_entries(root)
    for path, size, _ in entries:
        try:
            path.unlink()
            files += 1
            freed += size
        except FileNotFoundError:
            pass
    _remove_emptied(entries)
    return files, freed


def _remove_emptied(entries) -> None:
    """The video folders of ``entries`` that are empty now, removed."""
    for video in {p.parent for p, _, _ in entries}:
        try:
            video.rmdir()  # only when emptied
        except OSError:
            pass


def digest(*parts) -> str:
    h = hashlib.sha1()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p).tobytes())
            h.update(str(p.shape).encode())
        else:
            h.update(repr(p).encode())
    return h.hexdigest()[:20]


def keyframe_digest(k: Keyframe, options) -> str:
    return digest(k.half, k.step, k.box, k.edges.points, k.edges.angles, k.joints,
                  *k.support, repr(options))


def match_digest(k: Keyframe, options, sides: np.ndarray | None) -> str:
    """What a key frame's matches depend on: its edges, its half and step, the options and
    the quadrangle sides of its points that pruning uses (``sides``, from its joints; None
    without pruning). Not its joints, support or box as such: a joint moved without
    changing a side changes the transfer only."""
    part = k.edges.part if k.edges.part is not None else np.zeros(0)
    return digest("match", k.half, k.step, k.edges.points, k.edges.angles, part,
                  np.zeros(0) if sides is None else sides, repr(options))


def pack_pairs(pairs: list) -> dict[str, np.ndarray]:
    """Per-frame correspondences (``FrameResults.pairs`` of one key frame) as flat arrays:
    counts (N,) (-1: no match), key-frame point indices and displacements, the latter in
    float32 when that loses nothing (integer pixel points), else float64."""
    counts = np.array([-1 if p is None else len(p[0]) for p in pairs], np.int64)
    keys = [p[0] for p in pairs if p is not None]
    disp = [p[1] for p in pairs if p is not None]
    key = np.concatenate(keys).astype(np.int32) if keys else np.zeros(0, np.int32)
    dd = np.concatenate(disp).astype(np.float64) if disp else np.zeros((0, 2))
    small = dd.astype(np.float32)
    return {"pair_counts": counts, "pair_keys": key,
            "pair_disp": small if np.array_equal(small, dd) else dd}


def unpack_pairs(counts: np.ndarray, keys: np.ndarray, disp: np.ndarray) -> list | None:
    """``pack_pairs`` undone; None when the arrays do not fit together."""
    n_pairs = int(np.maximum(counts, 0).sum())
    if keys.ndim != 1 or disp.shape != (len(keys), 2) or len(keys) != n_pairs:
        return None
    ends = np.cumsum(np.maximum(counts, 0))
    out = []
    for c, e in zip(counts.tolist(), ends.tolist(), strict=True):
        out.append(None if c < 0 else (keys[e - c:e].astype(np.int64),
                                       disp[e - c:e].astype(np.float64)))
    return out


class PairSpill:
    """Correspondences of a run's matched frames on disk as they arrive, instead of every
    frame's in memory (a long video's would take GBs): per key frame, the pieces given
    with ``add`` (frames, their per-frame pairs) come back together with ``take``. The
    files live in a temporary folder, removed by ``close``."""

    def __init__(self):
        import tempfile

        self._dir = tempfile.TemporaryDirectory(prefix="kfstudio-pairs-")
        self._pieces: dict[int, list[Path]] = {}

    def add(self, i: int, frames, pairs: list) -> None:
        path = Path(self._dir.name) / f"{i}-{len(self._pieces.get(i, ()))}.npz"
        with open(path, "wb") as fh:
            np.savez(fh, frames=np.asarray(frames, np.int64), **pack_pairs(pairs))
        self._pieces.setdefault(i, []).append(path)

    def take(self, i: int, into: list) -> list:
        """``into`` (per frame) with key frame ``i``'s pieces put at their frames."""
        for path in self._pieces.pop(i, ()):
            with np.load(path) as d:
                rows = unpack_pairs(d["pair_counts"], d["pair_keys"], d["pair_disp"])
                for f, row in zip(d["frames"].tolist(), rows, strict=True):
                    into[f] = row
            path.unlink()
        return into

    def close(self) -> None:
        self._dir.cleanup()


def video_key(path) -> str:
    p = Path(path).resolve()
    st = p.stat()
    return f"{p.stem}-{digest(str(p), st.st_size, st.st_mtime_ns)}"


class ResultCache:
    def __init__(self, root, video_path):
        self.root = Path(root)
        self.dir = self.root / video_key(video_path)
        self.dir.mkdir(parents=True, exist_ok=True)

    def _save(self, name: str, compress: bool = True, **arrays) -> None:
        buf = io.BytesIO()
        (np.savez_compressed if compress else np.savez)(buf, **arrays)
        self.dir.mkdir(parents=True, exist_ok=True)  # another video's run may have emptied it
        write_bytes_atomic(self.dir / name, buf.getvalue())
        enforce_cap(self.root, cache_max(), keep=(self.dir / name,))

    def load_array(self, kind: str, key: str) -> np.ndarray | None:
        """A per-frame array (boxes, quadrangles) saved under ``kind`` and ``key``."""
        hit = self.load_arrays(kind, key)
        return None if hit is None or "array" not in hit else hit["array"]

    def save_array(self, kind: str, key: str, array: np.ndarray) -> None:
        self._save(f"{kind}-{key}.npz", array=array)

    def load_arrays(self, kind: str, key: str) -> dict[str, np.ndarray] | None:
        """Several arrays saved together under ``kind`` and ``key``; None when absent or
        unreadable (a damaged cache entry is recomputed, never an error)."""
        p = self.dir / f"{kind}-{key}.npz"
        if not p.exists():
            return None
        try:  # the file opened here, so that it is closed when np.load fails on it
            with open(p, "rb") as fh, np.load(fh, allow_pickle=False) as d:
                out = {k: d[k] for k in d.files}
        except Exception:  # BadZipFile, zlib.error, a truncated file: the cache is disposable
            return None
        try:
            os.utime(p)  # used now: the last to go when the cache is over its cap
        except OSError:
            pass
        return out

    def save_arrays(self, kind: str, key: str, compress: bool = True,
                    **arrays: np.ndarray) -> None:
        self._save(f"{kind}-{key}.npz", compress, **arrays)

    def load_keyframe(self, key: str, n_frames: int):
        """(distances, own costs, joints, joints' key, edge counts, boxes, quadrangles or
        None, correspondences per frame) of one key frame, or None."""
        d = self.load_arrays("kf", key)
        need = ("distances", "own_costs", "joints", "joints_key", "n_edges", "boxes", "quads",
                "pair_counts", "pair_keys", "pair_disp")
        if d is None or any(k not in d for k in need) or len(d["distances"]) != n_frames \
                or len(d["pair_counts"]) != n_frames:
            return None
        pairs = unpack_pairs(d["pair_counts"], d["pair_keys"], d["pair_disp"])
        if pairs is None:
            return None
        quads = d["quads"] if d["quads"].size else None
        return (d["distances"], d["own_costs"], d["joints"], str(d["joints_key"]),
                d["n_edges"], d["boxes"], quads, pairs)

    def save_keyframe(self, key: str, distances, own_costs, joints, joints_key: str,
                      n_edges, boxes, quads, pairs: list) -> None:
        """One key frame against every frame, with the regions (and quadrangles) each frame
        was matched in: a later run recomputes only the frames whose region moved. ``key``
        is what the matches depend on (``match_digest``), ``joints_key`` what the joints
        depend on besides; ``pairs`` the correspondences, to transfer moved joints again."""
        self._save(f"kf-{key}.npz", distances=distances, own_costs=own_costs, joints=joints,
                   joints_key=np.array(joints_key), n_edges=n_edges, boxes=boxes,
                   quads=np.zeros(0) if quads is None else quads, **pack_pairs(pairs))


class HistogramStore:
    """The frames' type histograms of one video, kept in its cache (``hist-<hash>.npz``, one
    per chunk of frames matched together, not compressed: reading one is much faster than
    building it, compressing it is not), and the frames' edges they were built from (under
    the same name, about 10 KB a frame and half). What ``track.pipeline.match_frames`` takes
    as ``histograms``: with them a key frame added or re-traced later is matched without
    reading a frame or building any frame's histogram again. About 0.75 MB a frame, so only
    the studio keeps them (where key frames are added one at a time), and one video's never
    take more than ``HISTOGRAM_SHARE`` of the cap: a long video keeps those of its first
    frames only, rather than writing and evicting its own over and over."""

    def __init__(self, cache: ResultCache):
        self.cache = cache

    def load(self, signature: list) -> dict[str, np.ndarray] | None:
        return self.cache.load_arrays("hist", digest(*signature))

    def save(self, signature: list, arrays: dict[str, np.ndarray]) -> bool:
        """Keep one chunk's histograms; False where they were not kept: the video's share
        of the cap is full, or the cap is, and older videos' histograms (the least recently
        used first) do not make room. A histogram never displaces a result (they are
        written in the worker processes, whose removals the run could not report)."""
        size = sum(a.nbytes for a in arrays.values())
        cap = cache_max()
        entries = cache_entries(self.cache.root)
        if self._held(entries) + size > HISTOGRAM_SHARE * cap:
            return False
        total = sum(s for _, s, _ in entries) + size
        for path, s, _ in entries:  # least recently used first
            if total <= cap:
                break
            if path.name.startswith("hist-") and path.parent != self.cache.dir:
                try:
                    path.unlink()
                except FileNotFoundError:  # another process removed it first
                    pass
                total -= s
        if total > cap:
            return False
        self.cache.save_arrays("hist", digest(*signature), compress=False, **arrays)
        return True

    def held(self) -> int:
        """Bytes of the histograms this video's folder holds."""
        return self._held(cache_entries(self.cache.root))

    def _held(self, entries) -> int:
        return sum(s for p, s, _ in entries
                   if p.parent == self.cache.dir and p.name.startswith("hist-"))
