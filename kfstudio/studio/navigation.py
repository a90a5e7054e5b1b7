"""Moving through the video: frames, key frames, detections and the frames worth checking."""

from __future__ import annotations

import numpy as np

from ..track.suggest import suggest_frame
from .timeline import following


class Navigation:
    """Methods of the Studio (``studio.app``) for moving through the video."""

    # -- navigation ----------------------------------------------------------------------------
    def go(self, t: int) -> None:
        t = int(np.clip(t, 0, len(self.reader) - 1))
        self.frame = t
        window = following(self.window, len(self.reader), t)
        if window != self.window:  # the zoomed timeline pans to keep the frame in view
            self.window = window
            self.redraw_timeline(force=True)
        if self.gui.frame.value != t:
            self.gui.frame.value = t  # its on_update redraws
        else:
            self.redraw()

    def step(self, n: int) -> None:
        self.go(self.frame + n)

    def jump(self, what: str, direction: int = 1) -> None:
        """Go to the next/previous key frame or detection, the worst frame, or the frame to
        check next; says so when there is nothing to go to."""
        t = self.frame
        if what in ("keyframe", "detection"):
            frames = (sorted(k["frame"] for k in self.session.keyframe_specs()
                             if k["frame"] >= 0) if what == "keyframe"
                      else sorted(self.detections))
            nxt = [f for f in frames if (f - t) * direction > 0]
            if nxt:
                self.go(min(nxt) if direction > 0 else max(nxt))
            else:
                where = "after" if direction > 0 else "before"
                self.notify("Nothing to go to", f"no {what.replace('keyframe', 'key frame')} "
                            f"{where} frame {t}" + ("" if frames else " (none yet)"))
            return
        if self.result is None:
            self.notify("Nothing to go to", "run the matcher (or open a track) first")
            return
        if what == "worst-distance":
            d = self.result.distances
            if d.shape[1] == 0 or not np.isfinite(d).any():
                self.notify("Nothing to go to", "this track has no matching distances (an "
                            "imported track): run the matcher to have them")
                return
            best = np.where(np.isfinite(d), d, -np.inf).min(axis=1, initial=np.inf)
            best = np.where(np.isfinite(best), best, -np.inf)
            self.go(int(np.argmax(best)))
        elif what == "worst-confidence":
            conf = self.result.joints[:, :, 3].mean(axis=1)
            if np.ptp(conf) == 0:
                self.notify("Nothing to go to", f"every frame has the same confidence "
                            f"({float(conf[0]):.2f}): none stands out")
                return
            self.go(int(np.argmin(conf)))
        elif what == "suggest":
            f = self.suggestion()
            if f is None:
                self.notify("Nothing to check", "every frame is next to a key frame or a "
                            "correction")
            else:
                self.go(f)

    def suggestion(self) -> int | None:
        """The frame whose correction is expected to help most (``track.suggest``): low
        confidence or a jump from its neighbours, far from the frames already fixed."""
        joints = self.result.joints.astype(np.float64).copy()
        fixed = {k["frame"] for k in self.session.keyframe_specs() if k["frame"] >= 0}
        for f, c in self.session.corrections().items():
            fixed.add(f)
            for j, v in c.items():
                joints[f, j, :3], joints[f, j, 3] = v, 1.0
        if self.analysis is not None:
            boxes = self.analysis.boxes
        elif "boxes" in self.result.meta and len(self.result.meta["boxes"]) == len(joints):
            boxes = np.asarray(self.result.meta["boxes"], np.float64)
        else:
            boxes = np.tile([0.0, 0.0, *self.reader.size], (len(joints), 1)).astype(float)
        return suggest_frame(joints, boxes, fixed)

