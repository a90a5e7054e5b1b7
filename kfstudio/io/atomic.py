"""Atomic file writes: a temp file in the same folder, fsync, then os.replace."""

from __future__ import annotations

import contextlib
import glob
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    The caller writes the temporary file by name (for libraries that want a path, such as
    OpenCV's video writer or numpy's savez); a crash leaves the old file untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(path, suffix or path.suffix)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix,
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
        _fsync_dir(path.parent)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


STALE_SECONDS = 3600.0  # a temp file this old was left by a killed write, not one running


def clean_stale(path: Path, suffix: str, max_age: float = STALE_SECONDS) -> list[Path]:
    """Remove the temp files an earlier, killed write of ``path`` left beside it (named
    ``.NAME.XXXXXXXX`` + suffix by ``atomic_path``, older than ``max_age``)."""
    ours = []
    for p in path.parent.glob(f".{glob.escape(path.name)}.*{glob.escape(suffix)}"):
        middle = p.name[len(path.name) + 2:len(p.name) - len(suffix)]
        if len(middle) == 8 and middle.replace("_", "").isalnum():  # else not one of ours
            ours.append(p)
    return remove_older(ours, max_age)


def remove_older(paths, max_age: float) -> list[Path]:
    """Remove the files of ``paths`` last written more than ``max_age`` seconds ago (a file
    that vanished or cannot be removed is left to the next sweep); the ones removed."""
    removed = []
    now = time.time()
    for p in paths:
        try:
            if p.is_file() and now - p.stat().st_mtime > max_age:
                p.unlink()
                removed.append(p)
        except OSError:
            pass
    return removed


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
