"""Corrections reach the track: after an edit, the frames near each corrected frame are
fused again with it (``track.corrections``), off the drawing thread, and the view follows.

The run's own track stays as it came (``run_result``); what is shown (``result``) is that
track with the committed corrections fused in. The correction itself shows at once (the
view lays it over the track); its neighbours follow when their window is fused, which
reads only that window's frames. Windows are kept by their frames and corrections, so undo
and redo find them again, until the next run replaces the track."""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

from ..io.video import open_video
from ..track.corrections import corrected_track
from .panels import LOG


class CorrectionFusion:
    """Methods of the Studio (``studio.app``) that fuse its corrections into the track."""

    def _init_corrections(self) -> None:
        self.run_result = None  # the run's (or imported) track, before the corrections
        self._windows: dict = {}  # fused windows of run_result (track.corrections)
        self._applied = None  # the corrections ``result`` holds
        self._correct_reader = None  # read by the correcting thread alone
        self._corrector = ThreadPoolExecutor(max_workers=1,
                                             thread_name_prefix="kfstudio-correct")
        self._corrector_closed = False

    def set_track(self, track) -> None:
        """A new track to show (a run's, an imported one, or None); the corrections are
        fused into it next (``follow_corrections``). Called with ``self.lock`` held."""
        self.run_result = self.result = track
        self._windows = {}
        self._applied = {} if track is not None else None
        self.follow_corrections()

    def follow_corrections(self) -> Future | None:
        """Fuse the committed corrections into the track in the correcting thread, if they
        changed since it last did (cheap to call after every edit)."""
        if self.run_result is None or self.run_result.fusion_input is None:
            return None
        try:
            return self._corrector.submit(self._fuse_corrections)
        except RuntimeError:  # the studio is closing
            return None

    def corrected_now(self):
        """The track with every committed correction fused in, waiting for the correcting
        thread (an export must not miss the last edit)."""
        done = self.follow_corrections()
        if done is not None:
            done.result()
        return self.result

    def _fuse_corrections(self) -> None:
        with self.lock:
            base, windows = self.run_result, self._windows
        fixes = self.session.corrections(live=False)
        if base is None or fixes == self._applied:
            return
        try:
            shown = corrected_track(base, fixes, self._frames_of(), windows)
        except Exception as exc:  # the correction stays laid over the track; said once
            if self._corrector_closed:
                return  # the studio closed its reader under it
            LOG.exception("fusing the corrections failed")
            self.notify("Correction not fused", f"the frames near it keep the run's joints: "
                        f"{exc}", color="yellow")
            with self.lock:
                if self.run_result is base:  # said once for these corrections
                    self._applied = fixes
            return
        with self.lock:
            if self.run_result is not base:  # a new run came meanwhile: it fuses them itself
                return
            self.result, self._applied = shown, fixes
        self.redraw_timeline(force=True)
        self.redraw()

    def _frames_of(self):
        """frame_range(a, b) over the video's frames, from a reader of this thread's own."""
        reader = self._correct_reader
        if reader is None or str(reader.path) != str(self.session.video):
            if reader is not None:
                reader.close()
            reader = self._correct_reader = open_video(self.session.video)

        def frame_range(a: int, b: int):
            for i in range(a, min(b, len(reader))):
                yield reader[i]
        return frame_range

    def _close_corrections(self) -> None:
        self._corrector_closed = True
        self._corrector.shutdown(wait=False, cancel_futures=True)
        if self._correct_reader is not None:
            self._correct_reader.close()
