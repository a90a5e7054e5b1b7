"""Display frames decoded ahead, so that a jump to any frame is a look-up, not a decode.

A frame of a compressed video read at random is decoded from the key frame before it: 34 ms
median and up to 98 ms on a 1080p clip, 55 ms on a real 360x640 phone video with long gaps
between key frames (docs/accuracy.md), most of a frame change. Read in order, a frame costs
a few ms. So a background thread, with its own reader, reads the video once from the start
and keeps each frame as the studio first sends it (at most ``DISPLAY_SIDE`` long),
JPEG-encoded: about 80 KB at 1280x720, 30 KB for the sample. It stops when ``BUDGET`` bytes
are kept: a longer video's later frames are decoded as before.
It waits while ``busy()`` (the matcher runs: the CPUs are its) and never takes the studio's
lock. What it keeps is lossy: the studio sends the exact frame once the frame has stayed
(``drawing.SHARPEN_S``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import cv2
import numpy as np

from ..io import open_video

BUDGET = 256 << 20  # bytes of encoded display frames kept per video
QUALITY = 92  # JPEG quality of what is kept (the studio sends at 85)
WAIT_S = 0.25  # how often a paused reader looks whether it may go on


class DisplayFrames:
    """The display images of one video, filled in order by a background thread."""

    def __init__(self, path, shrink: Callable[[np.ndarray], np.ndarray],
                 busy: Callable[[], bool] = lambda: False, budget: int | None = None):
        self._path, self._shrink, self._busy = path, shrink, busy
        self._budget = BUDGET if budget is None else budget
        self._kept: dict[int, bytes] = {}
        self._bytes = 0
        self._stop = threading.Event()
        self.finished = threading.Event()  # read to the end, or the budget is full
        self.error: str | None = None  # why it stopped early (an unreadable frame)
        self._thread = threading.Thread(target=self._run, name="kfstudio-prefetch",
                                        daemon=True)
        if self._budget > 0:
            self._thread.start()
        else:  # nothing to keep
            self.finished.set()

    def __len__(self) -> int:
        return len(self._kept)

    @property
    def bytes(self) -> int:
        return self._bytes

    def get(self, t: int) -> np.ndarray | None:
        """Frame ``t`` (BGR) as the studio first sends it, or None when not read yet."""
        data = self._kept.get(int(t))
        if data is None:
            return None
        return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        try:
            with open_video(self._path, cache=1, cache_bytes=0) as reader:
                for t in range(len(reader)):
                    while self._busy() and not self._stop.is_set():
                        time.sleep(WAIT_S)
                    if self._stop.is_set():
                        return
                    ok, data = cv2.imencode(".jpg", self._shrink(reader[t]),
                                            [cv2.IMWRITE_JPEG_QUALITY, QUALITY])
                    if not ok:
                        raise ValueError(f"frame {t} could not be encoded")
                    if self._bytes + len(data) > self._budget:
                        return
                    self._kept[t] = data.tobytes()  # one assignment: readers never see half
                    self._bytes += len(data)
        except Exception as exc:  # the studio reads the frame itself, and says what failed
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.finished.set()
