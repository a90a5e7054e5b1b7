"""Reading untrusted files: zip members, JSON and .npy arrays with sizes capped before
anything is inflated or allocated, and values checked at the boundary.

Every function takes the format's own error class and the place (``where``, usually the
file) and raises only that error, with a message naming the place and what is wrong; no
BadZipFile, zlib.error, MemoryError or UnicodeDecodeError escapes to the caller.

Caps: a member's declared size is checked before it is opened and its actual size while it
is streamed (a member that inflates past what it declared is corrupt); an array's declared
shape must fit the bytes that hold it before any memory is reserved for it.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from pathlib import Path, PurePosixPath

import numpy as np

MiB = 1 << 20
JSON_MAX = 64 * MiB       # metadata: manifest.json, track.json, truth.json, project.json
MEMBER_MAX = 512 * MiB    # any other member (arrays, images)
MEMBERS_MAX = 100_000     # entries in one archive
FRAMES_MAX = 10_000_000   # frames in one video (about 4 days at 25 fps)
COORD_MAX = 1e6           # px; joints and boxes beyond this are not from a video
CELLS_MAX = 10_000_000    # frames x joints a pose file may declare (320 MB at 4 float64)
PIXELS_MAX = 100_000_000  # an embedded image larger than 100 Mpx is refused before decoding


JSON_ITEMS_MAX = 5_000_000  # values in one JSON file (a small file of tiny items grows ~50x)
ARRAY_MAX = 64 * MiB       # one array member of a library (edge points, supports, patches)


def _limit(name: str, default: int) -> int:
    """A limit, or the environment variable ``name`` where a user raised it."""
    import os

    try:
        return max(int(os.environ.get(name, default)), 1)
    except ValueError:
        return default


def cells_max() -> int:
    """Frames x joints a file may declare (KFSTUDIO_MAX_CELLS raises it)."""
    return _limit("KFSTUDIO_MAX_CELLS", CELLS_MAX)


def pixels_max() -> int:
    """Pixels of one video frame or image (KFSTUDIO_MAX_PIXELS raises it)."""
    return _limit("KFSTUDIO_MAX_PIXELS", PIXELS_MAX)


def json_items_max() -> int:
    """Values in one JSON file (KFSTUDIO_MAX_JSON_ITEMS raises it)."""
    return _limit("KFSTUDIO_MAX_JSON_ITEMS", JSON_ITEMS_MAX)


def fail(error: type[Exception], where, message: str):
    raise error(f"{where}: {message}")


def open_zip(source, error: type[Exception], where=None, what: str = "zip file"
             ) -> zipfile.ZipFile:
    """A ZipFile over ``source`` (a path or bytes) whose directory is sane: at most
    MEMBERS_MAX entries, no member name that climbs out of the archive."""
    where = where if where is not None else source
    if isinstance(source, bytes | bytearray):
        source = io.BytesIO(source)
    elif not Path(source).is_file():
        fail(error, where, "no such file" if not Path(source).exists() else "not a file")
    try:
        zf = zipfile.ZipFile(source)
    except zipfile.BadZipFile as exc:
        fail(error, where, f"not a {what} ({exc})")
    except (OSError, EOFError, ValueError, OverflowError, NotImplementedError,
            zipfile.LargeZipFile) as exc:
        fail(error, where, f"truncated or damaged {what} ({type(exc).__name__}: {exc})")
    infos = zf.infolist()
    if len(infos) > MEMBERS_MAX:
        zf.close()
        fail(error, where, f"{len(infos)} members, more than the {MEMBERS_MAX} allowed")
    for info in infos:
        p = PurePosixPath(info.filename.replace("\\", "/"))
        if p.is_absolute() or ".." in p.parts or ":" in info.filename:
            zf.close()
            fail(error, where, f"member name {info.filename!r} is not allowed (it points "
                               "outside the archive)")
    return zf


def read_member(zf: zipfile.ZipFile, name: str, error: type[Exception], where,
                limit: int = MEMBER_MAX) -> bytes:
    """The bytes of member ``name``, refusing one that declares or inflates to more than
    ``limit`` bytes, or whose compressed stream is corrupt."""
    try:
        info = zf.getinfo(name)
    except KeyError:
        fail(error, where, f"{name} is missing from the archive")
    if info.file_size > limit:
        fail(error, where, f"member {name} declares {info.file_size} bytes, more than the "
                           f"{limit} allowed")
    try:
        with zf.open(info) as fh:  # in small reads: one big read inflates it all at once
            parts, total = [], 0
            while total <= limit and (part := fh.read(min(1 << 20, limit + 1 - total))):
                parts.append(part)
                total += len(part)
            data = b"".join(parts)
    except Exception as exc:  # BadZipFile (CRC), zlib.error, EOFError, NotImplementedError...
        fail(error, where, f"member {name} is corrupt ({type(exc).__name__}: {exc})")
    if len(data) > limit:
        fail(error, where, f"member {name} inflates to more than the {limit} bytes allowed")
    return data


def _no_constant(text: str):
    raise ValueError(f"{text} is not a number JSON allows")


def parse_json(data: bytes, error: type[Exception], where, limit: int = JSON_MAX,
               expect: type = dict, constants: bool = False):
    """Strict JSON from UTF-8 bytes: NaN/Infinity refused (unless ``constants``), nesting
    bounded, the top level of type ``expect``."""
    if len(data) > limit:
        fail(error, where, f"{len(data)} bytes of JSON, more than the {limit} allowed")
    # every value but the last follows a comma or opens a list or object: a bound on the
    # values, counted before Python makes an object of each (commas in strings count too)
    items = bytes(data).count(b",") + data.count(b"[") + data.count(b"{")
    if items > json_items_max():
        fail(error, where, f"about {items:,} values, more than the {json_items_max():,} "
                           "allowed (set KFSTUDIO_MAX_JSON_ITEMS to raise the limit)")
    try:
        text = bytes(data).decode("utf-8")
    except UnicodeDecodeError as exc:
        fail(error, where, f"not UTF-8 text ({exc})")
    try:
        doc = json.loads(text, parse_constant=None if constants else _no_constant)
    except json.JSONDecodeError as exc:
        fail(error, where, f"not valid JSON ({exc})")
    except ValueError as exc:
        fail(error, where, f"not valid JSON ({exc})")
    except RecursionError:
        fail(error, where, "not valid JSON (nested too deeply)")
    if expect is not None and not isinstance(doc, expect):
        fail(error, where, f"the top level must be a JSON {_json_name(expect)}")
    return doc


def read_json_file(path, error: type[Exception], limit: int = JSON_MAX, expect: type = dict):
    """A JSON file read with :func:`parse_json`, its size checked before it is read."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > limit:
            fail(error, path, f"{size} bytes, more than the {limit} allowed for this file")
        data = path.read_bytes()
    except FileNotFoundError:
        fail(error, path, "no such file")
    except OSError as exc:
        fail(error, path, f"cannot be read ({exc.strerror or exc})")
    return parse_json(data, error, path, limit, expect)


def _json_name(t: type) -> str:
    return {dict: "object", list: "array", str: "string"}.get(t, t.__name__)


def parse_npy(data: bytes, error: type[Exception], where, name: str, *,
              kinds: str = "biuf", ndim: int | None = None, tail: tuple | None = None,
              shape: tuple | None = None) -> np.ndarray:
    """An array from the bytes of a .npy file, its header checked before anything is
    allocated: a plain numeric dtype (no objects, no pickles), a shape whose size matches the
    bytes that follow exactly, and (when given) the expected ``ndim``, trailing dimensions
    ``tail`` or full ``shape``."""
    buf = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shp, fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        elif version in ((2, 0), (3, 0)):
            shp, fortran, dtype = np.lib.format.read_array_header_2_0(buf)
        else:
            raise ValueError(f"unknown .npy version {version}")
    except Exception as exc:  # the header is untrusted text: any parse failure is "corrupt"
        fail(error, where, f"{name} is not a numpy array ({type(exc).__name__}: {exc})")
    if dtype.hasobject or dtype.kind not in kinds or dtype.fields is not None:
        fail(error, where, f"{name} has dtype {dtype}, expected a plain numeric array")
    if ndim is not None and len(shp) != ndim:
        fail(error, where, f"{name} has {len(shp)} dimensions, expected {ndim}")
    if tail is not None and tuple(shp[len(shp) - len(tail):]) != tuple(tail):
        fail(error, where, f"{name} has shape {shp}, expected (..., "
                           f"{', '.join(map(str, tail))})")
    if shape is not None and tuple(shp) != tuple(shape):
        fail(error, where, f"{name} has shape {shp}, expected {tuple(shape)}")
    count = math.prod(int(s) for s in shp)
    offset = buf.tell()
    if count * dtype.itemsize != len(data) - offset:
        fail(error, where, f"{name} declares shape {shp} ({count * dtype.itemsize} bytes) but "
                           f"holds {len(data) - offset} bytes (truncated or corrupt)")
    arr = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    arr = arr.reshape(shp[::-1]).T if fortran else arr.reshape(shp)
    return np.array(arr, dtype=dtype.newbyteorder("="))


def read_npz(data: bytes, error: type[Exception], where, expected: dict[str, dict]
             ) -> dict[str, np.ndarray]:
    """The arrays ``expected`` (name -> parse_npy keywords, with ``shape`` and ``dtype``
    giving the size cap) from the bytes of an .npz archive."""
    out = {}
    with open_zip(bytes(data), error, where, "numpy archive") as zf:
        for key, spec in expected.items():
            spec = dict(spec)
            cap = MEMBER_MAX
            if "shape" in spec:
                cap = math.prod(spec["shape"]) * np.dtype(spec.pop("dtype", "f8")).itemsize
                cap += 4096
            else:
                spec.pop("dtype", None)
            raw = read_member(zf, f"{key}.npy", error, where, cap)
            out[key] = parse_npy(raw, error, where, key, **spec)
    return out


# -- values at the boundary ---------------------------------------------------------------------
def integer(value, error: type[Exception], where, field: str, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi] (a JSON number that is a whole number is accepted)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        fail(error, where, f"{field} must be an integer, got {_short(value)}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        fail(error, where, f"{field} must be an integer, got {value!r}")
    if not lo <= value <= hi:
        fail(error, where, f"{field} must be in {lo}..{hi}, got {_short(value)}")
    return int(value)


def number(value, error: type[Exception], where, field: str, lo: float = -math.inf,
           hi: float = math.inf, *, open_lo: bool = False) -> float:
    """``value`` as a finite float in [lo, hi] ((lo, hi] with ``open_lo``)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        fail(error, where, f"{field} must be a number, got {_short(value)}")
    try:
        v = float(value)
    except OverflowError:
        fail(error, where, f"{field} is out of range")
    if not math.isfinite(v):
        fail(error, where, f"{field} must be finite, got {v!r}")
    if v < lo or v > hi or (open_lo and v == lo):
        rng = f"({lo}, {hi}]" if open_lo else f"[{lo}, {hi}]"
        fail(error, where, f"{field} must be in {rng}, got {v!r}")
    return v


def text(value, error: type[Exception], where, field: str, *, empty: bool = False) -> str:
    if not isinstance(value, str) or (not empty and not value):
        fail(error, where, f"{field} must be a {'' if empty else 'non-empty '}string, "
                           f"got {_short(value)}")
    return value


def finite_array(value, error: type[Exception], where, field: str, *, tail: tuple = (),
                 limit: float = COORD_MAX, dtype=np.float64) -> np.ndarray:
    """``value`` (nested lists or an array) as a finite float array of shape (n, *tail) with
    every entry within +-``limit``."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as exc:
        fail(error, where, f"{field} must be numbers ({exc})")
    if arr.ndim != 1 + len(tail) or tuple(arr.shape[1:]) != tuple(tail):
        want = "(n" + "".join(f", {s}" for s in tail) + ")"
        fail(error, where, f"{field} must have shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        fail(error, where, f"{field} holds a value that is not finite (NaN or inf)")
    if arr.size and np.abs(arr).max() > limit:
        fail(error, where, f"{field} holds {np.abs(arr).max():g}, beyond +-{limit:g}")
    return arr


def box(value, error: type[Exception], where, field: str = "box") -> tuple[float, ...]:
    """(x0, y0, x1, y1), finite, within COORD_MAX, x1 > x0 and y1 > y0."""
    if not isinstance(value, list | tuple) or len(value) != 4:
        fail(error, where, f"{field} must be [x0, y0, x1, y1], got {_short(value)}")
    b = tuple(number(v, error, where, field, -COORD_MAX, COORD_MAX) for v in value)
    if not (b[2] > b[0] and b[3] > b[1]):
        fail(error, where, f"{field} {list(b)} is empty (needs x1 > x0 and y1 > y0)")
    return b


def _short(value) -> str:
    r = repr(value)
    return r if len(r) <= 60 else r[:57] + "..."
