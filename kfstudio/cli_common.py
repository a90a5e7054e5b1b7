"""What both halves of the command line share: the user-facing error, argument types that
refuse bad values while parsing, and the report of an unexpected failure."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import traceback
from pathlib import Path


class CliError(Exception):
    """An error to report to the user as one line, with exit status 2."""


def _whole(text: str, lo: int, say: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if v < lo:
        raise argparse.ArgumentTypeError(f"must be {say}, got {v}")
    return v


def positive_int(text: str) -> int:
    return _whole(text, 1, "at least 1")


def count(text: str) -> int:
    """A whole number >= 0."""
    return _whole(text, 0, "0 or more")


def positive_float(text: str) -> float:
    v = finite_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be greater than 0, got {text}")
    return v


def non_negative_float(text: str) -> float:
    v = finite_float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return v


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def output_file(text: str) -> str:
    """A file to write: not empty, not a folder, in a folder that exists and is writable
    (checked before any work is done, so a long run never ends in an unwritable path)."""
    import os

    if not text.strip():
        raise argparse.ArgumentTypeError("must name a file to write, got an empty path")
    path = Path(text).expanduser()
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; name a file inside it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise argparse.ArgumentTypeError(f"{text}: not writable here")
    return text


def port(text: str) -> int:
    v = count(text)
    if not 0 < v < 65536:
        raise argparse.ArgumentTypeError(f"must be a port number 1..65535, got {v}")
    return v


def log_dir() -> Path:
    """Where crash reports go: logs/ in the per-user cache folder."""
    from .io.cache import user_cache_dir

    return user_cache_dir() / "logs"


def report_crash(command: str, exc: BaseException) -> Path | None:
    """Write the traceback of an unexpected error to a log file; its path (None when no log
    could be written)."""
    text = "".join(traceback.format_exception(exc))
    stamp = time.strftime("%Y%m%d-%H%M%S")
    try:
        folder = log_dir()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"crash-{stamp}-{os.getpid()}.log"
        path.write_text(f"kfstudio {command}\nargv: {sys.argv!r}\n\n{text}", encoding="utf-8")
        return path
    except OSError:
        return None
