"""The matcher run in the background: progress, Cancel, the lanes filling in, the summary
and what it says when the library does not fit."""

from __future__ import annotations

import threading
import time

import numpy as np

from ..analysis import analyse, cached_keyframes, own_keyframes, track
from ..detection import detect, detect_by_motion
from ..io.cache import evicted, eviction_note, results_cache_dir
from ..preview import preview
from ..track.pipeline import PipelineOptions
from ..track.region import anchoring_frames
from .panels import LOG


class Cancelled(Exception):
    pass


def run_summary(analysis, library, redone: dict[str, int], n_detections: int,
                unanchored: int = 0) -> str:
    """What a run recomputed (the rest came from the cache) and what it found;
    ``unanchored``: key frames of this video that do not anchor the region."""
    k = len(analysis.recomputed)
    parts = [f"matched {k} of {len(library.keyframes)} key frames anew" if k else
             "matches from the cache"]
    again = len(analysis.retransferred)
    if again:
        parts.append(f"joints of {again} key frame{'s' if again > 1 else ''} moved without "
                     "matching again")
    chain = redone.get("chain", 0)
    parts.append(f"joints located on {chain} frames" if chain else "joints from the cache")
    parts.append(f"{n_detections} detections")
    empty = len(analysis.empty_frames())
    if empty:
        parts.append(f"{empty} frames without edge points in the region")
    if unanchored:  # added where the region was right (track.region.anchoring_frames)
        parts.append(f"{unanchored} key frame{'s' if unanchored > 1 else ''} left the region "
                     "as it was (it fitted there)")
    fitted = analysis.regions.fitted
    if fitted is not None:  # moved to look like the key frames (track.region_fit)
        parts.append(f"regions scaled x{fitted[0]:.2f} to look like the key frames")
    if analysis.quads is not None:
        lost = int((~np.isfinite(analysis.quads).all(axis=(2, 3))).any(axis=1).sum())
        if lost:  # the reference key frame's colours did not fit there (other clothes)
            parts.append(f"head/body regions not found on {lost} frames (their colours do "
                         "not fit the key frame's): matched unpruned there")
    return "; ".join(parts)




def strokes_found(analysis, result, library) -> dict:
    """The detections the timeline shows: the distance curves' (``detect``), or where no key
    frame of the stroke agrees with the video's frames (a library made on another person)
    while the library fits it by look, the stroke read off the track
    (``detect_by_motion``; not on a first pass, whose frames between are interpolated)."""
    try:
        found = detect(analysis, library)
    except ValueError:
        return {"detections": []}
    verdict = result.meta.get("fit", {}).get("verdict")
    if (found["detections"] or not found["rejected"] or verdict == "does not fit"
            or "preview" in result.meta):
        return found
    try:
        return detect_by_motion(analysis, library, result, found["keyframe"])
    except ValueError:  # a stroke of one key frame: nothing to move towards
        return found


class MatcherJob:
    """Methods of the Studio (``studio.app``) for the matcher run in the background."""

    # -- running the matcher in the background -------------------------------------------------
    @property
    def library(self):
        return self.session.library(self.image_of)

    def run_matcher(self, client=None) -> threading.Thread | None:
        if self.job is not None and self.job.is_alive():
            return None
        self.cancel.clear()
        self.job = threading.Thread(target=self._match_job, args=(client,), daemon=True)
        self.job.start()
        return self.job

    def _show(self, analysis, result, library) -> list[int]:
        """Show a run's (or a first pass's) track, curves and detections; their frames."""
        found = strokes_found(analysis, result, library)
        det = found["detections"]
        with self.lock:
            self.analysis = analysis
            self.set_track(result)  # the corrections made so far are fused in next
            if "preview" not in result.meta:  # the full run: nothing left to refine
                self.refined = None
            self.detections = [d["frame"] for d in det]
            self.detection_info = {d["frame"]: d for d in det}
            self.stroke = found
            self.curves = np.where(np.isfinite(analysis.results.distances),
                                   analysis.results.distances, np.nan)
        self.redraw_timeline(force=True)
        self.redraw()
        return self.detections

    def _anchoring_frames(self, library) -> tuple[set[int], set[int]]:
        """The frames whose key frames anchor the region in this run, and those of every
        own key frame: fixed at the first run, and a key frame added later only where the
        last run's region missed it (``track.region.anchoring_frames``): one added where the
        region was right is matched alone, every other frame's matches stay cached."""
        own = {f: ks[0].box for f, ks in own_keyframes(library, self.session.video).items()}
        with self.lock:
            before = self.analysis
        regions = (before.regions.boxes if before is not None
                   and len(before.regions.boxes) == len(self.reader) else None)
        pinned = self.session.region_anchors()
        frames = anchoring_frames(own, pinned and pinned[0], regions,
                                  seen=pinned and pinned[1])
        return frames, set(own)

    def _first_pass(self, library, options, progress, note, anchoring=None) -> None:
        """Every k-th frame tracked and the rest filled (``kfstudio.preview``),
        with its detections, shown while the full run matches every frame; kept if that run
        is cancelled."""
        t0 = time.perf_counter()
        analysis, first = preview(self.session.video, library,
                                  workers=self.workers, progress=progress,
                                  user_regions=self.session.regions(),
                                  analyse_options={"options": options,
                                                   "region_keyframes": anchoring},
                                  track_options={"level": self.level})
        with self.lock:  # the full run's chunks mark their frames (the timeline's bar)
            self.refined = np.zeros(len(self.reader), bool)
        self._show(analysis, first, library)
        if note:
            note.title = "Matching: first pass shown"
            note.body = (f"every {first.meta['preview']['every']}th frame tracked in "
                         f"{time.perf_counter() - t0:.0f} s, the rest filled in; now matching "
                         "every frame")

    def _match_job(self, client) -> None:
        gui = self.gui
        note = client.add_notification("Matching", "preparing key frames", loading=True,
                                       with_close_button=False) if client else None
        gui.run.disabled = True
        gui.cancel.disabled = False
        try:
            library = self.library
            if not library.keyframes:
                raise ValueError("make or upload a key frame first")
            # each half's settings fixed at its first run: a key frame added later is
            # matched alone, the others' matches stay cached (Session.pin_settings)
            library = self.session.pin_settings(library)
            n = len(self.reader)
            with self.lock:
                self.curves = np.full((n, len(library.keyframes)), np.nan)
                self.curve_names = [k.name for k in library.keyframes]

            redone: dict[str, int] = {}

            def progress(stage, done, total) -> None:
                if self.cancel.is_set():
                    raise Cancelled
                redone[stage] = total
                gui.progress.value = 100.0 * done / max(total, 1)
                if note:
                    stage_name = {"preview": "first pass: reading every k-th frame",
                                  "region": "following the person",
                                  "region fit": "fitting the region to the key frames",
                                  "body": "head and body",
                                  "appearance": "comparing with the key frames",
                                  "match": "matching", "chain": "locating joints",
                                  "fuse": "fusing over time"}.get(stage, stage)
                    note.body = f"{stage_name}: {done} of {total} frames"

            def partial(frames, dist, columns) -> None:
                with self.lock:
                    for c_local, c in enumerate(columns):
                        self.curves[frames, c] = dist[:, c_local]
                    if self.refined is not None:  # over a first pass: its progress
                        self.refined[frames] = True
                try:
                    self.redraw_curves()
                except Exception:  # a drawing fault must not cost the run its results
                    LOG.exception("drawing the partial curves failed")

            options = PipelineOptions(prune=self.level != "transfer")
            anchoring, judged = self._anchoring_frames(library)
            # nothing shown yet and most key frames to match anew: a first pass in seconds
            if self.result is None and 2 * cached_keyframes(
                    self.session.video, library, options, results_cache_dir()) < len(
                    library.keyframes):
                self._first_pass(library, options, progress, note, anchoring)
            removed_before = evicted()
            analysis = analyse(self.session.video, library, options, workers=self.workers,
                               cache_dir=results_cache_dir(), progress=progress,
                               partial=partial, user_regions=self.session.regions(),
                               region_keyframes=anchoring, keep_histograms=True)
            self.session.pin_region_anchors(anchoring, judged)
            if note:
                note.body = "locating joints"
            result = track(analysis, library, level=self.level, workers=self.workers,
                           progress=progress)
            detections = self._show(analysis, result, library)
            if note:
                note.title = "Matching done"
                note.body = run_summary(analysis, library, redone, len(detections),
                                        len(judged - anchoring))
            fit = result.meta["fit"]
            if fit["verdict"] != "fits":  # said plainly, and kept until closed
                foreign = bool(self.session.foreign_keyframes())
                self.notify("Library does not fit" if fit["verdict"] == "does not fit" else
                            "Library fits in part", fit["message"] + (
                                " Or press \"Adapt the library to this video\": its key "
                                "frames re-made here, for you to check." if foreign else ""),
                            color="red" if fit["verdict"] == "does not fit" else "yellow",
                            stay=True)
            removed = eviction_note(removed_before)
            if removed:  # the next run of what was removed recomputes it
                self.notify("Cache full", removed)
        except Cancelled:
            if note:
                note.title, note.body = "Matching cancelled", "results so far are kept"
        except Exception as exc:  # shown to the user, never lost silently
            if self.cancel.is_set():  # stopped under it (the studio is closing): not a failure
                return
            if note:
                note.title, note.body, note.color = "Matching failed", str(exc), "red"
            LOG.exception("matching failed")
        finally:
            gui.run.disabled = False
            gui.cancel.disabled = True
            gui.progress.value = 100.0
            if note:
                note.loading = False
                note.with_close_button = True
                note.auto_close_seconds = 4.0

