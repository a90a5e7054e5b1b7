"""What the studio shows for the current frame: the image, its overlays, the readout, the
timeline. Latest wins (``redraw``): a burst of requests from several clients draws once or
twice."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np

from ..shape.edges import edges_from_image
from ..track.fit import rarely_found
from ..track.keyframes import half_joints
from ..track.pipeline import PipelineOptions, frame_edges
from . import overlays, timeline
from .view import (
    SCALE,
    Z_JOINT,
    box_segments,
    polyline_segments,
    skeleton_segments,
)

TIMELINE_REDRAW_S = 0.5  # at most this often while the matcher fills the lanes
# A frame is sent at most this long (its long side, px) while the user moves through the
# video: the canvas shows about that much of it (1600 px screen less the panel), and a 1080p
# frame cost 13 ms to flip and 5-15 ms to encode at full size. Once the frame has stayed for
# SHARPEN_S it is sent again at full size, for zooming in on a joint.
DISPLAY_SIDE = 1280
SHARPEN_S = 0.3


class Drawing:
    """Methods of the Studio (``studio.app``) for what the studio shows for the current frame."""

    def redraw(self) -> float:
        """Update the image and every overlay for the current frame; returns seconds taken.

        Latest wins: a call while another thread draws returns at once and that thread draws
        once more when it is done, so a burst of slider moves from several clients costs a
        redraw or two, not one each (they queued on the lock and stalled the server)."""
        with self._draw_gate:
            if self._drawing:
                self._dirty = True
                return 0.0
            self._drawing = True
        took = 0.0
        try:
            while True:
                self._dirty = False
                took = self._redraw_once()
                with self._draw_gate:
                    if not self._dirty:
                        self._drawing = False
                        return took
        except BaseException:
            with self._draw_gate:
                self._drawing = False
            raise

    def display_image(self, image: np.ndarray) -> np.ndarray:
        """The frame (BGR) as it is first sent to the browser: at most DISPLAY_SIDE long."""
        h, w = image.shape[:2]
        scale = DISPLAY_SIDE / max(h, w)
        if scale >= 1:
            return image
        return cv2.resize(image, (round(w * scale), round(h * scale)),
                          interpolation=cv2.INTER_AREA)

    def _show_image(self, t: int, image: np.ndarray | None,
                    shown: np.ndarray | None = None) -> None:
        """The frame's image node: the display-size image now (``shown``, read ahead, or
        made from ``image``), the exact full one once the frame has stayed SHARPEN_S (a
        newer redraw or another frame cancels it)."""
        if shown is None:
            shown = self.display_image(image)
        # viser flips RGB to BGR again to encode: a contiguous RGB copy is what it flips fast
        self.image_node.image = cv2.cvtColor(shown, cv2.COLOR_BGR2RGB)
        self._shown_id = shown_id = self._shown_id + 1
        if shown is image:
            return

        def sharpen() -> None:
            with self.lock:
                if self._shown_id == shown_id and self.frame == t:
                    self.image_node.image = cv2.cvtColor(self.reader[t], cv2.COLOR_BGR2RGB)
                    self.server.flush()

        timer = threading.Timer(SHARPEN_S, sharpen)
        timer.daemon = True
        timer.start()

    def _redraw_once(self) -> float:
        t0 = time.perf_counter()
        with self.lock:
            t, v, sk = self.frame, self.view, self.session.skeleton
            # the display image read ahead (``prefetch``); the frame itself only where it is
            # not read yet or an overlay looks at its pixels
            needs_pixels = self.gui.show_edges.value or self.gui.show_field.value
            shown = None if needs_pixels else self.prefetched.get(t)
            image = self.reader[t] if shown is None else None
            joints, prov = self.frame_joints(t)
            spec = self.current_keyframe()
            with self.server.atomic():
                self._show_image(t, image, shown)
                conf = self.frame_confidence(t)
                for j, node in enumerate(self.joint_nodes):
                    seen = joints[j, 2] > 0
                    node.visible = bool(seen)
                    if seen:
                        node.position = tuple(v.to_world(joints[j, :2], Z_JOINT))
                        style = overlays.joint_style(prov[j], conf[j])
                        if style != self._joint_colours[j]:
                            node.image = overlays.disk_image(*style[:1], hollow=style[1])
                            self._joint_colours[j] = style
                self.n_skeleton.points = skeleton_segments(v, joints, sk.edges)
                box = self._box(t, spec)
                self.n_roi.points = box_segments(v, box) if box is not None else np.zeros(
                    (0, 2, 3), np.float32)
                colour = overlays.REGION_COLOURS[self._box_source(t, spec)]
                self.n_roi.colors = np.tile(np.array(colour, np.uint8),
                                            (len(self.n_roi.points), 2, 1))
                self.n_quads.points = self._quad_segments(t)
                self.n_sil.points = (polyline_segments(v, spec["silhouette"], spec["closed"])
                                     if spec else np.zeros((0, 2, 3), np.float32))
                self.n_edges.points = self._edge_points(t, image, box)
                seg, agree = self._field(t, image)
                self.n_field.points = seg
                self.n_field.colors = np.where(
                    agree[:, None, None], np.array(overlays.FIELD_AGREE, np.uint8),
                    np.array(overlays.FIELD_DISAGREE, np.uint8)).astype(np.uint8).repeat(
                    2, axis=1) if len(seg) else np.zeros((0, 2, 3), np.uint8)
                self.n_marker.points = self.n_marker_shadow.points = v.marker(t)
            self.gui.readout.content = self._readout(t, prov)
        # sent now, not at the end of viser's 1/60 s message window
        self.server.flush()
        self._follow_keyframe()
        return time.perf_counter() - t0

    def _box(self, t, spec):
        if spec and spec.get("box"):
            return spec["box"]
        drawn = self.session.regions().get(t)
        if drawn is not None:
            return drawn
        if self.analysis is not None:
            return self.analysis.boxes[t]
        return None

    def _box_source(self, t, spec) -> str:
        if spec and spec.get("box"):
            return "keyframe"
        if t in self.session.regions():
            return "user"
        if self.analysis is not None:
            return self.analysis.regions.source_names()[t]
        return "none"

    def _quad_segments(self, t):
        if self.analysis is None or self.analysis.quads is None or not self.gui.show_quads.value:
            return np.zeros((0, 2, 3), np.float32)
        q = self.analysis.quads[t]
        found = [polyline_segments(self.view, q[r], True) for r in range(len(q))
                 if np.isfinite(q[r]).all()]  # a region whose colours did not fit is absent
        return np.concatenate(found) if found else np.zeros((0, 2, 3), np.float32)

    def _edge_points(self, t, image, box):
        if not self.gui.show_edges.value or box is None:
            return np.zeros((0, 3), np.float32)
        key = (t, tuple(np.round(box, 1)))
        if key not in self._edges_cache:
            image = self.reader[t] if image is None else image  # ticked meanwhile
            if len(self._edges_cache) > 64:
                self._edges_cache.clear()
            e = edges_from_image(image, box, region="whole", step=4)
            self._edges_cache[key] = self.view.to_world(
                overlays.thinned(e.points)).astype(np.float32)
        return self._edges_cache[key]

    def _field(self, t, image):
        """The correspondences that moved the selected joint on this frame: its support
        points in the chosen key frame -> their matches, green where they agree with the
        joint's displacement, red where not."""
        empty = (np.zeros((0, 2, 3), np.float32), np.zeros(0, bool))
        if (not self.gui.show_field.value or self.result is None or self.analysis is None
                or not len(self.result.halves)):  # an imported track has no analysis
            return empty
        j = self.session.skeleton.index(self.gui.joint.value)
        sk = self.session.skeleton
        h = next((i for i, half in enumerate(self.result.halves)
                  if j in half_joints(sk, half)), None)
        if h is None:
            return empty
        k = int(self.result.chosen[t, h])
        if k < 0:
            return empty
        key = self.library.keyframes[k]
        image = self.reader[t] if image is None else image  # ticked meanwhile
        matcher = PipelineOptions(prune=False).make_matcher()
        edges = frame_edges(image, self.analysis.boxes[t], key.half, key.step)
        m = matcher.match(matcher.prepare_many([key.edges])[0], edges)
        if not m:
            return empty
        seg, agree = overlays.with_arrowheads(*overlays.field_pairs(key, m.pairs, edges.points,
                                                                    j))
        return self.view.to_world(seg).astype(np.float32).reshape(-1, 2, 3), agree

    def frame_confidence(self, t: int) -> np.ndarray:
        """(J,) confidence of each joint shown at frame t (1 where nothing is estimated)."""
        n_j = len(self.session.skeleton.joints)
        if self.result is None or self.result.joints.shape[1] != n_j:
            return np.ones(n_j)
        return np.asarray(self.result.joints[t, :, 3], np.float64)

    def _readout(self, t: int, prov) -> str:
        lines = [f"**frame {t}** / {len(self.reader) - 1}"]
        spec = self.session.keyframe_at(t)
        if spec:
            lines.append(f"key frame **{spec['name']}** ({spec['half']})")
            copied = spec.get("unconfirmed", [])
            if copied:
                lines.append(f"{len(copied)} joints copied from the track, not confirmed "
                             "(rings): place or drag them, or press Confirm joints")
        if self.result is not None:
            for h, half in enumerate(self.result.halves):
                k = int(self.result.chosen[t, h])
                if k >= 0:
                    d = float(self.result.distances[t, k])
                    lines.append(f"{half}: {self.result.keyframe_names[k]}, distance {d:.2f}")
            conf = self.result.joints[t, :, 3]
            lines.append(f"mean confidence {float(conf.mean()):.2f}")
            fit = self.result.meta.get("fit")
            if fit and t < len(fit["per_frame"]):
                here = fit["per_frame"][t]
                lines.append(f"library fit here {here:.2f} ("
                             + ("its key frames agree" if here >= 1 else
                                "few agreeing points: the joints lean on motion") + ")")
        d = self.detection_info.get(t)
        if d is not None:
            extra = (f", score {d['score']:.2f} (the stroke's mean normalised distance; lower "
                     f"is closer), speed x{d['speed']:.2f}" if "speed" in d else "")
            if "progress" in d:  # read off the track (detection.detect_by_motion)
                extra = (f", by the tracked joints' motion (its {self.stroke.get('at')}; "
                         f"{d['progress']:.2f} of the way to {self.stroke.get('next')}): no "
                         "key frame agrees with this video's frames")
            lines.append(f"detected **{d['keyframe']}**{extra}")
        if t in self.session.regions():  # drawn here since the run: what the next one uses
            lines.append("region: **yours** (drawn here; the next run anchors the region on it)")
        elif self.analysis is not None:
            r = self.analysis.regions
            lines.append(f"region: {r.source_names()[t]}, confidence "
                         f"{float(r.confidence[t]):.2f}")
            found = r.found_share()
            if rarely_found(found):
                lines.append(f"the person finder found the person on only {100 * found:.0f}% "
                             "of the frames it searched: the region is carried by motion "
                             "from a few of them; draw it (shift-drag) or mark a key frame")
            if self.analysis.results.n_edges[t].max() == 0:
                lines.append("**no edge points in the region**: no distance on this frame")
        if "user" in prov:
            lines.append(f"{prov.count('user')} joints corrected by you")
        return "  \n".join(lines)

    def timeline_data(self) -> timeline.TimelineData:
        """What the timeline shows now: the lanes of the key frames matched (or, before a
        run, of the session's key frames), detections, marks and the track's confidence."""
        specs = self.session.keyframe_specs()
        names = list(self.curve_names) or [k["name"] for k in specs]
        curves = self.curves if self.curves.shape[1] == len(names) else np.full(
            (len(self.reader), len(names)), np.nan)
        conf = filled = None
        if self.result is not None and self.result.n_frames == len(self.reader):
            conf = self.result.joints[:, :, 3].mean(axis=1)
            sampled = self.result.meta.get("preview", {}).get("sampled")
            if sampled is not None:  # a first pass: the frames it did not track
                filled = np.ones(len(self.reader), bool)
                filled[np.asarray(sampled, np.int64)] = False
        dets = [(f, self.detection_info.get(f, {}).get("keyframe", "detection"),
                 self.detection_info.get(f, {}).get("score")) for f in self.detections]
        return timeline.TimelineData(
            len(self.reader), curves, names,
            # only key frames made on this video have a frame here (a library's from another
            # video name frames of that video)
            keyframe_frames=sorted({k["frame"] for k in specs if k["frame"] >= 0
                                    and self.session.keyframe_at(k["frame"]) is not None}),
            corrections=sorted(self.session.corrections()), detections=dets,
            confidence=conf, window=self.window, filled=filled,
            refined=None if filled is None else self.refined,
            **self._stroke_curves(names))

    def _stroke_curves(self, names: list[str]) -> dict:
        """The plot's stroke: detection's score and depth, and its key frames' curves."""
        st = self.stroke or {}
        score = st.get("stroke_score")
        if score is None or len(score) != len(self.reader):
            return {}
        stroke = st.get("keyframe", "").removesuffix("_mirrored")
        specs = self.session.keyframe_specs()
        first = next((k for k in specs if k["name"] == stroke), None)
        # the stroke's key frames: its half's, from the same video (as detection reads them)
        same = [] if first is None else [
            i for i, n in enumerate(names) for k in specs
            if k["name"] == n and k.get("source") == first.get("source")
            and k["half"] == first["half"]]
        return {"stroke_score": np.asarray(score, float), "depth": st.get("depth"),
                "plotted": same or None}

    def zoom_timeline(self, factor: float | None) -> None:
        """Zoom the timeline about the current frame (``factor`` < 1: in), or show every
        frame (None)."""
        self.window = (None if factor is None else
                       timeline.zoomed(self.window, len(self.reader), self.frame, factor))
        self.redraw_timeline(force=True)

    def redraw_timeline(self, force: bool = False) -> None:
        """Render the timeline again when what it shows changed (``force``: always)."""
        with self.lock:
            data = self.timeline_data()
            key = (data.names, data.keyframe_frames, data.corrections, len(data.detections),
                   int(np.isfinite(data.curves).sum()), data.confidence is not None,
                   data.window, data.stroke_score is not None,
                   None if data.refined is None else int(np.sum(data.refined)))
            if not force and key == self._timeline_key:
                return
            self._timeline_key = key
            image, layout = timeline.render(data)
            v = self.view
            old = getattr(v, "timeline", None)
            v.set_timeline(layout)
            if self.n_timeline is None or old is None or old.height != layout.height:
                if self.n_timeline is not None:
                    self.n_timeline.remove()
                self.n_timeline = self.server.scene.add_image(
                    "/strip/timeline", image, v.w / SCALE, v.strip_height, format="png",
                    position=v.strip_centre())
                for client in self.server.get_clients().values():
                    self.reset_camera(client)
            else:
                self.n_timeline.image = image
            if hasattr(self, "n_marker"):
                self.n_marker.points = self.n_marker_shadow.points = v.marker(self.frame)

    def redraw_curves(self) -> None:
        """After new distances: the timeline (throttled while a run fills it)."""
        now = time.perf_counter()
        in_run = threading.current_thread() is self.job  # the matcher's partial results
        if in_run and now - self._timeline_at < TIMELINE_REDRAW_S:
            return
        self._timeline_at = now
        self.redraw_timeline()

