"""Video in and out through OpenCV: mp4/avi/mov files and folders of images.

Frame counts are exact (counted by decoding once when the container's count is not
trustworthy), fps stays a float, and random access is frame accurate: a seek goes to the
nearest earlier position OpenCV reports and decodes forward, with a small cache.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from .atomic import atomic_path

FORWARD = 16  # frames decoded forward rather than seeking, until the costs are measured
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
# frames per video file, counted once per process: (resolved path, size, mtime in ns) ->
# count; a file written again has another size or time and is counted again
_FRAME_COUNTS: dict[tuple[str, int, int], int] = {}
FRAME_COUNTS_KEPT = 256


class VideoError(ValueError):
    """A video that cannot be opened or read; the message says which and why."""


def write_video(path, frames: Iterable[np.ndarray], fps: float, size: tuple[int, int]) -> int:
    """Write BGR frames (H, W, 3) uint8 of ``size`` (W, H) to an mp4 atomically.

    Returns the number of frames written.
    """
    count = 0
    with atomic_path(path, suffix=Path(path).suffix or ".mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
        if not writer.isOpened():
            raise VideoError(f"{path}: OpenCV cannot open an mp4 writer here")
        try:
            for frame in frames:
                if frame.shape[:2] != (size[1], size[0]):
                    raise VideoError(f"frame {count} is {frame.shape[1]}x{frame.shape[0]}, "
                                     f"expected {size[0]}x{size[1]}")
                writer.write(np.ascontiguousarray(frame))
                count += 1
        finally:
            writer.release()
    return count


class VideoReader:
    """Frame-accurate reader of a video file or an image folder.

    Args:
        path: a video file or a folder of images (sorted by name).
        grey: return (H, W) grey frames instead of BGR.
        max_side: downscale frames whose longer side exceeds this many px (None: never).
        cache: number of decoded frames kept, and at most ``cache_bytes`` of them (a 4K
            frame is 25 MB: the byte budget keeps the memory of a reader bounded for any
            input, while small videos keep ``cache`` frames).
    """

    def __init__(self, path, *, grey: bool = False, max_side: int | None = None, cache: int = 32,
                 cache_bytes: int = 96 << 20):
        self.path = Path(path)
        self.grey = grey
        self.max_side = max_side
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_size = cache
        self._cache_bytes = cache_bytes
        self._cached_bytes = 0
        self._cap = None
        self._next = 0
        # what one decoded frame and one seek cost here, measured as they happen (seconds,
        # running means): a read ahead decodes forward while that is cheaper than a seek
        self._grab_s: float | None = None
        self._seek_s: float | None = None
        if self.path.is_dir():
            self._files = sorted(p for p in self.path.iterdir()
                                 if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self._files:
                raise VideoError(f"{self.path}: the folder holds no images "
                                 f"({', '.join(IMAGE_SUFFIXES)})")
            first = self._read_image(0)
            self.fps, self.n_frames = 25.0, len(self._files)
            self._native = (first.shape[1], first.shape[0])
        else:
            self._files = None
            self._open()

    # -- opening -------------------------------------------------------------------------
    def _open(self) -> None:
        if not self.path.exists():
            raise VideoError(f"{self.path}: no such file")
        if self.path.stat().st_size == 0:
            raise VideoError(f"{self.path}: the file is empty")
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise VideoError(f"{self.path}: OpenCV cannot open it (corrupt or unknown format)")
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        _check_pixels(self.path, w, h)  # before the first frame is decoded
        ok, frame = cap.read()
        if not ok or frame is None:
            cap.release()
            raise VideoError(f"{self.path}: no frame can be decoded (corrupt or empty video)")
        self.fps = float(cap.get(cv2.CAP_PROP_FPS)) or 25.0
        self._native = (frame.shape[1], frame.shape[0])
        self._cap = cap
        self._next = 1
        self.n_frames = self._count_frames()
        self._seek(0)

    def _count_frames(self) -> int:
        """The number of frames, decoded once per file version and process: a video is opened
        many times a run (each stage, each worker's chunk, each studio re-run), and counting
        decodes it whole (0.15 s for the sample, minutes for an hour)."""
        st = self.path.stat()
        key = (str(self.path.resolve()), st.st_size, st.st_mtime_ns)
        n = _FRAME_COUNTS.get(key)
        if n is None:
            n = self._decode_count()
            _FRAME_COUNTS[key] = n
            while len(_FRAME_COUNTS) > FRAME_COUNTS_KEPT:
                _FRAME_COUNTS.pop(next(iter(_FRAME_COUNTS)), None)
        return n

    def _decode_count(self) -> int:
        # container counts are often off by a few frames; decoding once is exact
        n = 1
        while self._cap.grab():
            n += 1
        return n

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __len__(self) -> int:
        return self.n_frames

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the returned frames."""
        w, h = self._native
        s = self._scale()
        return (round(w * s), round(h * s)) if s != 1 else (w, h)

    def _scale(self) -> float:
        side = max(self._native)
        return self.max_side / side if self.max_side and side > self.max_side else 1.0

    # -- reading ---------------------------------------------------------------------------
    def __getitem__(self, index: int) -> np.ndarray:
        if not isinstance(index, int | np.integer):
            raise TypeError(f"frame index must be an integer, got {type(index).__name__}")
        index = int(index)
        if index < 0:
            index += self.n_frames
        if not 0 <= index < self.n_frames:
            raise IndexError(f"frame {index} is outside 0..{self.n_frames - 1} of {self.path}")
        if index in self._cache:
            self._cache.move_to_end(index)
            return self._cache[index]
        frame = self._read_image(index) if self._files is not None else self._read_video(index)
        frame = self._convert(frame)
        frame.setflags(write=False)
        self._cache[index] = frame
        self._cached_bytes += frame.nbytes
        while len(self._cache) > 1 and (len(self._cache) > self._cache_size
                                        or self._cached_bytes > self._cache_bytes):
            self._cached_bytes -= self._cache.popitem(last=False)[1].nbytes
        return frame

    def __iter__(self):
        for i in range(self.n_frames):
            yield self[i]

    def _read_image(self, index: int) -> np.ndarray:
        _check_image_pixels(self._files[index])
        img = cv2.imread(str(self._files[index]), cv2.IMREAD_COLOR)
        if img is None:
            raise VideoError(f"{self._files[index]}: cannot be read as an image")
        return img

    def _seek(self, index: int) -> None:
        self._cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        self._next = int(self._cap.get(cv2.CAP_PROP_POS_FRAMES))
        if self._next != index:  # the backend landed elsewhere: restart and decode forward
            self._cap.release()
            self._cap = cv2.VideoCapture(str(self.path))
            self._next = 0

    def _forward(self, index: int) -> bool:
        """Whether to reach ``index`` by decoding forward rather than seeking: while the
        frames between cost less than a seek (FORWARD frames at most until both are
        measured; a 1080p seek cost 35 ms, as much as 15 decoded frames)."""
        ahead = index - self._next
        if ahead < 0:
            return False
        if self._grab_s is None or self._seek_s is None:
            return ahead <= FORWARD
        return ahead * self._grab_s <= self._seek_s

    def _read_video(self, index: int) -> np.ndarray:
        if self._cap is None:
            raise VideoError(f"{self.path}: the reader is closed")
        if not self._forward(index):
            t0 = time.perf_counter()
            self._seek(index)
            self._seek_s = _mean(self._seek_s, time.perf_counter() - t0)
        while self._next < index:
            t0 = time.perf_counter()
            if not self._cap.grab():
                raise VideoError(f"{self.path}: decoding stopped at frame {self._next}")
            self._grab_s = _mean(self._grab_s, time.perf_counter() - t0)
            self._next += 1
        ok, frame = self._cap.read()
        if not ok:
            raise VideoError(f"{self.path}: frame {index} cannot be decoded")
        self._next += 1
        return frame

    def _convert(self, frame: np.ndarray) -> np.ndarray:
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        s = self._scale()
        if s != 1:
            frame = cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA)
        if self.grey:
            frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        return frame


def _mean(mean: float | None, value: float) -> float:
    return value if mean is None else 0.8 * mean + 0.2 * value


def _check_pixels(path, w: int, h: int) -> None:
    from .safe import pixels_max

    if w * h > pixels_max():
        raise VideoError(f"{path}: frames of {w}x{h} pixels, more than the {pixels_max():,} "
                         "allowed (set KFSTUDIO_MAX_PIXELS to raise the limit)")


def _check_image_pixels(path) -> None:
    """An image's declared size, read from its header before it is decoded."""
    from PIL import Image

    try:
        with Image.open(path) as img:
            w, h = img.size
    except Exception:  # not an image PIL knows: OpenCV says so when it reads it
        return
    _check_pixels(path, w, h)


def open_video(path, **kwargs) -> VideoReader:
    """A VideoReader for a file with a video suffix or an image folder."""
    path = Path(path)
    if not path.is_dir() and path.suffix.lower() not in VIDEO_SUFFIXES:
        raise VideoError(f"{path}: not a video ({', '.join(VIDEO_SUFFIXES)}) or image folder")
    return VideoReader(path, **kwargs)
