"""Person boxes given by the user (``--boxes FILE``): frame -> x0, y0, x1, y1 in pixels.

Two layouts are read:
- CSV with the columns ``frame,x0,y0,x1,y1`` (a header row is optional; 0-based frames);
- COCO-style JSON: ``annotations`` with ``image_id`` and ``bbox`` [x, y, width, height],
  frames from ``images[].frame_index`` (what kfstudio's COCO export writes), else from the
  images' order by id; or a plain list of ``{"frame": F, "bbox": [x, y, w, h]}``.
A frame listed twice keeps the larger box (a COCO file with several people per frame is
ambiguous; the user can filter it first).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from . import safe


class BoxesFormatError(ValueError):
    """A boxes file that cannot be read."""


def _box(path, where: str, x0, y0, x1, y1) -> tuple[float, float, float, float]:
    try:
        b = tuple(float(v) for v in (x0, y0, x1, y1))
    except (TypeError, ValueError):
        raise BoxesFormatError(f"{path}: {where}: the box must be 4 numbers, got "
                               f"{[x0, y0, x1, y1]}") from None
    if not all(math.isfinite(v) for v in b):
        raise BoxesFormatError(f"{path}: {where}: the box {list(b)} is not finite")
    if b[2] <= b[0] or b[3] <= b[1]:
        raise BoxesFormatError(f"{path}: {where}: the box {list(b)} needs x1 > x0 and y1 > y0")
    return b


def _frame(path, where: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise BoxesFormatError(f"{path}: {where}: frame must be an integer, got {value!r}")
    try:
        f = float(value)
    except ValueError:
        raise BoxesFormatError(f"{path}: {where}: frame must be an integer, got "
                               f"{value!r}") from None
    if not f.is_integer() or f < 0 or f > 1e9:
        raise BoxesFormatError(f"{path}: {where}: frame must be an integer >= 0, got {value!r}")
    return int(f)


def _add(out: dict, frame: int, box) -> None:
    area = (box[2] - box[0]) * (box[3] - box[1])
    old = out.get(frame)
    if old is None or area > (old[2] - old[0]) * (old[3] - old[1]):
        out[frame] = box


def _read_csv(path: Path, text: str) -> dict[int, tuple]:
    out: dict[int, tuple] = {}
    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    if rows and rows[0][0].strip().lower() == "frame":
        rows = rows[1:]
    for i, row in enumerate(rows, 1):
        if len(row) != 5:
            raise BoxesFormatError(f"{path}: row {i}: expected frame,x0,y0,x1,y1, got {row}")
        where = f"row {i}"
        _add(out, _frame(path, where, row[0].strip()), _box(path, where, *row[1:]))
    return out


def _read_json(path: Path, data) -> dict[int, tuple]:
    out: dict[int, tuple] = {}
    if isinstance(data, list):
        items = [(_frame(path, f"item {i}", d.get("frame") if isinstance(d, dict) else None),
                  d.get("bbox"), f"item {i}") for i, d in enumerate(data)]
    elif isinstance(data, dict) and isinstance(data.get("annotations"), list):
        images = data.get("images") or []
        if not isinstance(images, list) or not all(isinstance(m, dict) for m in images):
            raise BoxesFormatError(f"{path}: 'images' must be a list of objects")
        ordered = sorted(images, key=lambda m: m.get("id", 0))
        frames = {m.get("id"): m.get("frame_index", i) for i, m in enumerate(ordered)}
        items = []
        for i, a in enumerate(data["annotations"]):
            if not isinstance(a, dict) or a.get("image_id") not in frames:
                raise BoxesFormatError(f"{path}: annotation {i} names no listed image")
            items.append((_frame(path, f"annotation {i}", frames[a["image_id"]]),
                          a.get("bbox"), f"annotation {i}"))
    else:
        raise BoxesFormatError(f"{path}: expected COCO 'annotations' or a list of "
                               "{frame, bbox}")
    for frame, bbox, where in items:
        if not isinstance(bbox, list) or len(bbox) != 4:
            raise BoxesFormatError(f"{path}: {where}: bbox must be [x, y, width, height]")
        try:
            x, y, w, h = (float(v) for v in bbox)
        except (TypeError, ValueError):
            raise BoxesFormatError(f"{path}: {where}: bbox must be 4 numbers") from None
        _add(out, frame, _box(path, where, x, y, x + w, y + h))
    return out


def read_boxes(path, n_frames: int | None = None) -> dict[int, tuple]:
    """Person boxes by frame from a CSV or JSON file (see the module's docstring)."""
    path = Path(path)
    try:
        if path.stat().st_size > safe.JSON_MAX:
            raise BoxesFormatError(f"{path}: larger than the {safe.JSON_MAX} bytes allowed")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BoxesFormatError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BoxesFormatError(f"{path}: cannot be read ({exc})") from None
    try:
        if path.suffix.lower() == ".json" or text.lstrip().startswith(("{", "[")):
            out = _read_json(path, safe.parse_json(text.encode("utf-8"), BoxesFormatError, path,
                                                   expect=None))
        else:
            out = _read_csv(path, text)
    except (TypeError, ValueError, OverflowError, AttributeError, csv.Error) as exc:
        if isinstance(exc, BoxesFormatError):
            raise
        raise BoxesFormatError(f"{path}: malformed ({type(exc).__name__}: {exc})") from None
    if not out:
        raise BoxesFormatError(f"{path}: holds no boxes")
    if n_frames is not None:
        late = [f for f in out if f >= n_frames]
        if late:
            raise BoxesFormatError(f"{path}: frame {min(late)} is beyond the video's "
                                   f"{n_frames} frames")
    return out
