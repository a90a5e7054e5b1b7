"""The viser studio: thin callbacks that call the Session and redraw the view."""

from __future__ import annotations

import asyncio
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import viser

from ..analysis import analyse, detect, track
from ..io.cache import results_cache_dir
from ..io.export import export_track
from ..io.library import read_library, write_library
from ..io.track import read_track
from ..io.video import open_video
from ..model import PROVENANCE, Skeleton
from ..shape.edges import edges_from_image
from ..track.keyframes import half_joints
from ..track.pipeline import PipelineOptions, frame_edges
from ..track.suggest import suggest_frame
from . import overlays, timeline
from .panels import LOG, build_gui, guard
from .session import Session, as_array, safe_stem
from .view import (
    FOV,
    SCALE,
    Z_JOINT,
    View,
    box_segments,
    polyline_segments,
    skeleton_segments,
)

TIMELINE_REDRAW_S = 0.5  # at most this often while the matcher fills the lanes


class Cancelled(Exception):
    pass


def _on_event_loop() -> bool:
    """Whether this runs on an asyncio loop (viser's, for an async callback)."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


def run_summary(analysis, library, redone: dict[str, int], n_detections: int) -> str:
    """What a run recomputed (the rest came from the cache) and what it found."""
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
    if analysis.quads is not None:
        lost = int((~np.isfinite(analysis.quads).all(axis=(2, 3))).any(axis=1).sum())
        if lost:  # the reference key frame's colours did not fit there (other clothes)
            parts.append(f"head/body regions not found on {lost} frames (their colours do "
                         "not fit the key frame's): matched unpruned there")
    return "; ".join(parts)


class Studio:
    """One server, one video's Session at a time (``videos`` can be switched)."""

    def __init__(self, server: viser.ViserServer, videos, *, library=None, project=None,
                 workers: int = 1, level: str = "full", track=None):
        self.server = server
        self.videos = [str(v) for v in videos]
        self.library_path, self.project_root = library, project
        # a track to review (imported from another tool, or an earlier run): shown with its
        # provenance, corrected and promoted like a matched one
        self.track_path = track
        self.imported = read_track(track) if track else None
        self.skeleton = (read_library(library).skeleton if library else
                         self.imported.skeleton if self.imported else Skeleton.person())
        self.workers, self.level = workers, level
        self.url: str | None = None  # the address to open, token included (serve.start)
        self.lock = threading.RLock()
        self.job: threading.Thread | None = None
        self.cancel = threading.Event()
        self._drags: dict = {}  # client id -> what its drag started on (see _drag_handler)
        self._draw_gate = threading.Lock()  # guards the flags of redraw() and _draw_later()
        self._drawing = self._dirty = False
        self._draw_queued: set[str] = set()
        # redraws asked for on the event loop (drag previews) run here, one at a time
        self._drawer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kfstudio-draw")
        # every drag's work, in the order its events came (see _drag_handler)
        self._dragger = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kfstudio-drag")
        self._drag_seq: dict = {}
        server.scene.configure_environment_map(None)
        self.gui = build_gui(self)
        self.open_video(self.videos[0])

    # -- video and session ---------------------------------------------------------------------
    def open_video(self, path: str) -> None:
        """Switch to ``path``: the new video and its project are opened first, and the old
        ones are closed only when that worked (a bad video leaves the current one open).
        Only a video the studio was started with can be opened: the path comes from a client."""
        if str(path) not in self.videos:
            raise ValueError(f"{path}: not one of the videos this studio was started with")
        with self.lock:
            reader = open_video(path)  # VideoError for a bad file: nothing has changed yet
            project = (Path(self.project_root) / safe_stem(path) if self.project_root
                       else None)
            try:
                # a project keeps its own skeleton unless a library or track names one
                given = bool(self.library_path or self.imported)
                session = Session(path, project, skeleton=self.skeleton if given else None)
                if self.library_path and not session.keyframe_specs():
                    session.import_library(Path(self.library_path).read_bytes())
            except Exception:
                reader.close()
                raise
            if getattr(self, "session", None):
                self.session.close()
                self.reader.close()
            self.reader, self.session = reader, session
            self.session.listeners.append(self._on_edit)
            self.skeleton = self.session.skeleton
            w, h = self.reader.size
            self.view = View(w, h, len(self.reader))
            self.frame = 0
            self.analysis = None
            self.result = None
            if self.imported is not None and self.imported.n_frames == len(reader):
                self.result = self.imported
            self.detections: list[int] = []
            self.detection_info: dict[int, dict] = {}
            self.curves = np.full((len(self.reader), 0), np.nan)
            self.curve_names: list[str] = []
            self._edges_cache: dict = {}
            self._timeline_key = None
            self._timeline_at = 0.0
            self._build_scene()
        self.gui.frame.max = len(self.reader) - 1
        self.gui.frame.value = 0
        if list(self.gui.joint.options) != list(self.skeleton.joints):
            self.gui.joint.options = list(self.skeleton.joints)
            self.gui.other_joint.options = list(self.skeleton.joints)
        self.refresh_keyframe_list()
        self.redraw()
        for line in self.session.recovery:
            self.notify("Project recovered", line, color="yellow")

    def notify(self, title: str, body: str, client=None, color: str | None = None,
               stay: bool = False) -> None:
        """A notification for ``client`` (or every client connected); ``stay``: until closed."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            c.add_notification(title, body, color=color,
                               auto_close_seconds=None if stay else 8.0, with_close_button=True)

    def image_of(self, t: int) -> np.ndarray:
        return self.reader[int(t)]

    def _build_scene(self) -> None:
        sc = self.server.scene
        v = self.view
        self.image_node = sc.add_image("/frame", self.reader[0][:, :, ::-1], v.w / SCALE,
                                       v.h / SCALE, format="jpeg", jpeg_quality=85)
        empty = np.zeros((0, 2, 3), np.float32)
        self.n_skeleton = sc.add_line_segments("/overlay/skeleton", empty,
                                               colors=overlays.BONE, thickness=2.5,
                                               thickness_units="screen")
        self.n_roi = sc.add_line_segments("/overlay/roi", empty, colors=(255, 255, 0),
                                          thickness=1.5, thickness_units="screen")
        self.n_quads = sc.add_line_segments("/overlay/quads", empty, colors=(0, 255, 255),
                                            thickness=1.5, thickness_units="screen")
        self.n_sil = sc.add_line_segments("/overlay/silhouette", empty,
                                          colors=overlays.SILHOUETTE, thickness=2.0,
                                          thickness_units="screen")
        self.n_field = sc.add_line_segments("/overlay/field", empty,
                                            colors=overlays.FIELD_AGREE, thickness=1.5,
                                            thickness_units="screen")
        self.n_edges = sc.add_point_cloud("/overlay/edges", np.zeros((0, 3), np.float32),
                                          colors=overlays.EDGES,
                                          point_size=overlays.EDGE_SIZE * v.w / SCALE,
                                          point_shape="circle", precision="float32")
        self.n_timeline = None
        self.redraw_timeline(force=True)
        # the current-frame marker: white on a black shadow, visible on any lane colour
        self.n_marker_shadow = sc.add_line_segments("/strip/marker_shadow", empty,
                                                    colors=(0, 0, 0), thickness=6.0,
                                                    thickness_units="screen")
        self.n_marker = sc.add_line_segments("/strip/marker", empty, colors=(255, 255, 255),
                                             thickness=2.0, thickness_units="screen")
        self.joint_nodes = []
        self._build_joint_nodes()
        pos, look = v.camera_pose()
        ic = self.server.initial_camera
        ic.fov, ic.look_at, ic.up, ic.position = FOV, look, (0, -1, 0), pos
        for client in self.server.get_clients().values():
            self.reset_camera(client)
        sc.on_click()(guard(self, self._on_click))
        sc.on_click(modifier="alt")(guard(self, self._on_alt_click))
        sc.on_rect_select()(guard(self, self._on_rect))
        sc.on_rect_select(modifier="shift")(guard(self, self._on_shift_rect))

    def _build_joint_nodes(self) -> None:
        """One draggable marker per joint of the session's skeleton (again after the
        skeleton is edited)."""
        for node in self.joint_nodes:
            node.remove()
        self.joint_nodes = []
        self._joint_colours: list = []
        size = 0.075 * max(self.view.w, self.view.h) / 640  # about 7 px of a 640 px frame
        for j in range(len(self.session.skeleton.joints)):
            # flat (unlit) disks: a lit sphere comes out dark without an environment map
            node = self.server.scene.add_image(
                f"/joints/j{j}", overlays.disk_image(overlays.PROVENANCE_COLOURS["none"]),
                size, size, format="png", position=(0, 0, Z_JOINT), visible=False)
            node.on_drag("left")(guard(self, self._drag_handler(j)))
            self.joint_nodes.append(node)
            self._joint_colours.append(None)

    def _on_edit(self, op: str) -> None:
        """After any edit: follow a changed skeleton (markers, joint list; a track made on
        the old skeleton no longer applies), then redraw."""
        sk = self.session.skeleton
        if sk != self.skeleton:
            with self.lock:
                self.skeleton = sk
                self._build_joint_nodes()
                self.result = self.analysis = None
                self.curves = np.full((len(self.reader), 0), np.nan)
                self.curve_names = []
            self.gui.joint.options = list(sk.joints)
            if hasattr(self.gui, "other_joint"):
                self.gui.other_joint.options = list(sk.joints)
            self.notify("Skeleton changed", f"{len(sk.joints)} points; run the matcher again "
                        "to track them")
        if _on_event_loop() or threading.current_thread().name.startswith("kfstudio-drag"):
            # never draw on the server's event loop, nor hold up the drags: drawn in the
            # drawing thread, the latest state once for a burst
            self._draw_later(self._after_edit)
        else:
            self._after_edit()

    def _draw_later(self, fn) -> None:
        """Run ``fn`` (a redraw) in the drawing thread; one queued at a time per function: a
        burst of edits queues one redraw, which draws the state as it is when it runs."""
        with self._draw_gate:
            if fn.__name__ in self._draw_queued:
                return
            self._draw_queued.add(fn.__name__)

        def run() -> None:
            with self._draw_gate:
                self._draw_queued.discard(fn.__name__)
            fn()

        try:
            self._drawer.submit(run)
        except RuntimeError:  # the studio is closing: nothing more to draw
            pass

    def _after_edit(self) -> None:
        self.redraw_timeline()
        self.redraw()

    def camera_pose_for(self, client) -> tuple[tuple, tuple]:
        """(position, look_at) for this client's viewport (before its first camera message
        its size is unknown: the whole viewport is assumed free)."""
        try:
            aspect = float(client.camera.aspect)
        except (AssertionError, ZeroDivisionError):
            return self.view.camera_pose()
        # the panel is docked beside the canvas (serve.py): the canvas is all free
        return self.view.camera_pose(aspect)

    def reset_camera(self, client) -> None:
        """Fit the frame and the timeline into the part of this client's viewport the panel
        leaves free (all of it while the panel is collapsed or the viewport is narrow)."""
        pos, look = self.camera_pose_for(client)
        client.camera.up_direction = (0, -1, 0)
        client.camera.fov = FOV
        with client.atomic():
            client.camera.look_at = look
            client.camera.position = pos
            # looking along +z with y down is the identity in viser's (OpenCV) camera frame;
            # set it outright so the pose does not depend on the order the client applies
            # the properties above
            client.camera.wxyz = (1.0, 0.0, 0.0, 0.0)

    # -- what is shown for the current frame ---------------------------------------------------
    def current_keyframe(self) -> dict | None:
        """The key frame being edited: the one made from the current frame (of two there,
        the one the Key frame selector names)."""
        return self.session.keyframe_at(self.frame, self.gui.keyframes.value)

    def _follow_keyframe(self) -> None:
        """The Key frame selector and name field show the key frame being edited, or
        "(none)" on a frame that has none (never a key frame of another frame)."""
        spec = self.current_keyframe()
        want = spec["name"] if spec else "(none)"
        if want not in self.gui.keyframes.options:
            self.refresh_keyframe_list()
        if self.gui.keyframes.value != want:
            self.gui.keyframes.value = want
        if spec:
            self.gui.name.value, self.gui.half.value = spec["name"], spec["half"] or "upper"

    def frame_joints(self, t: int) -> tuple[np.ndarray, list[str]]:
        """(J, 3) joints shown at frame t and each joint's provenance."""
        sk = self.session.skeleton
        spec = self.session.keyframe_at(t)
        if spec is not None:
            return as_array(spec["joints"]), ["keyframe"] * len(sk.joints)
        joints = np.zeros((len(sk.joints), 3))
        prov = ["none"] * len(sk.joints)
        if self.result is not None:
            joints = self.result.joints[t, :, :3].astype(np.float64)
            prov = [PROVENANCE[p] for p in self.result.provenance[t]]
        for j, v in self.session.corrections().get(t, {}).items():
            joints[j], prov[j] = v, "user"
        return joints, prov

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

    def _redraw_once(self) -> float:
        t0 = time.perf_counter()
        with self.lock:
            t, v, sk = self.frame, self.view, self.session.skeleton
            image = self.reader[t]
            joints, prov = self.frame_joints(t)
            spec = self.current_keyframe()
            with self.server.atomic():
                self.image_node.image = image[:, :, ::-1]
                conf = self.frame_confidence(t)
                for j, node in enumerate(self.joint_nodes):
                    seen = joints[j, 2] > 0
                    node.visible = bool(seen)
                    if seen:
                        node.position = tuple(v.to_world(joints[j, :2], Z_JOINT))
                        colour = overlays.joint_colour(prov[j], conf[j])
                        if colour != self._joint_colours[j]:
                            node.image = overlays.disk_image(colour)
                            self._joint_colours[j] = colour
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
        if not self.gui.show_field.value or self.result is None or not len(self.result.halves):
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
        matcher = PipelineOptions(prune=False).make_matcher()
        edges = frame_edges(image, self.analysis.boxes[t], key.half, key.step)
        m = matcher.match(matcher.prepare_many([key.edges])[0], edges)
        if not m:
            return empty
        seg, agree = overlays.field_pairs(key, m.pairs, edges.points, j)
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
            lines.append(f"detected **{d['keyframe']}**{extra}")
        if t in self.session.regions():  # drawn here since the run: what the next one uses
            lines.append("region: **yours** (drawn here; the next run anchors the region on it)")
        elif self.analysis is not None:
            r = self.analysis.regions
            lines.append(f"region: {r.source_names()[t]}, confidence "
                         f"{float(r.confidence[t]):.2f}")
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
        conf = None
        if self.result is not None and self.result.n_frames == len(self.reader):
            conf = self.result.joints[:, :, 3].mean(axis=1)
        dets = [(f, self.detection_info.get(f, {}).get("keyframe", "detection"),
                 self.detection_info.get(f, {}).get("score")) for f in self.detections]
        return timeline.TimelineData(
            len(self.reader), curves, names,
            # only key frames made on this video have a frame here (a library's from another
            # video name frames of that video)
            keyframe_frames=sorted({k["frame"] for k in specs if k["frame"] >= 0
                                    and self.session.keyframe_at(k["frame"]) is not None}),
            corrections=sorted(self.session.corrections()), detections=dets,
            confidence=conf)

    def redraw_timeline(self, force: bool = False) -> None:
        """Render the timeline again when what it shows changed (``force``: always)."""
        with self.lock:
            data = self.timeline_data()
            key = (data.names, data.keyframe_frames, data.corrections, len(data.detections),
                   int(np.isfinite(data.curves).sum()), data.confidence is not None)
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

    # -- navigation ----------------------------------------------------------------------------
    def go(self, t: int) -> None:
        t = int(np.clip(t, 0, len(self.reader) - 1))
        self.frame = t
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
            best = np.where(np.isfinite(d), d, -np.inf).min(axis=1, initial=np.inf)
            best = np.where(np.isfinite(best), best, -np.inf)
            self.go(int(np.argmax(best)))
        elif what == "worst-confidence":
            self.go(int(np.argmin(self.result.joints[:, :, 3].mean(axis=1))))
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

    # -- editing -------------------------------------------------------------------------------
    def pixel_of_event(self, origin, direction):
        hit = self.view.ray_hit(origin, direction)
        return None if hit is None else (hit, self.view.to_pixel(hit))

    def _on_click(self, ev) -> None:
        got = self.pixel_of_event(ev.ray_origin, ev.ray_direction)
        if got is None:
            return
        hit, uv = got
        f = self.view.strip_frame(hit)
        if f is not None:
            self.go(f)
            return
        if not self.view.in_image(uv):
            return
        self.click_pixel(uv)

    def click_pixel(self, uv) -> None:
        """A plain click on the image at pixel uv, by the current mode."""
        mode = self.gui.mode.value
        spec = self.current_keyframe()
        j = self.session.skeleton.index(self.gui.joint.value)
        if mode == "silhouette" and spec:
            self.session.edit("add_vertex", name=spec["name"], x=uv[0], y=uv[1])
        elif mode == "joints":
            if spec:
                self.session.edit("set_joint", name=spec["name"], joint=j, x=uv[0], y=uv[1])
            else:
                self.session.edit("correct_joint", frame=self.frame, joint=j, x=uv[0], y=uv[1])
            self._advance_joint(j)

    def _advance_joint(self, j: int) -> None:
        names = self.session.skeleton.joints
        self.gui.joint.value = names[(j + 1) % len(names)]

    def _on_alt_click(self, ev) -> None:
        got = self.pixel_of_event(ev.ray_origin, ev.ray_direction)
        spec = self.current_keyframe()
        if got is None or not spec or not spec["silhouette"]:
            return
        pts = np.asarray(spec["silhouette"])
        i = int(np.argmin(np.hypot(*(pts - np.asarray(got[1])).T)))
        self.session.edit("delete_vertex", name=spec["name"], index=i)

    def _rect_pixels(self, ev):
        from viser import transforms

        cam = ev.client.camera
        out = []
        for sx, sy in (ev.screen_min, ev.screen_max):
            tan_v = np.tan(cam.fov / 2)
            d = transforms.SO3(np.asarray(cam.wxyz)).as_matrix() @ np.array(
                [(2 * sx - 1) * tan_v * cam.aspect, (2 * sy - 1) * tan_v, 1.0])
            hit = self.view.ray_hit(cam.position, d)
            if hit is None:
                return None
            out.append(self.view.to_pixel(hit))
        (x0, y0), (x1, y1) = out
        return [min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)]

    def _on_rect(self, ev) -> None:
        spec = self.current_keyframe()
        if self.gui.mode.value != "erase" or not spec:
            return
        box = self._rect_pixels(ev)
        if box:
            self.session.edit("erase_edges", name=spec["name"], box=box)

    def _on_shift_rect(self, ev) -> None:
        """Shift-drag: the key frame's region, or on any other frame a region that anchors
        the region tracker there (no key frame is made)."""
        spec = self.current_keyframe()
        box = self._rect_pixels(ev)
        if not box:
            return
        if spec:
            self.session.edit("set_box", name=spec["name"], box=box)
        else:
            self.session.edit("set_region", frame=self.frame, box=box)

    def _drag_handler(self, j: int):
        async def on_drag(ev) -> None:
            # On the event loop: only note what the drag is on, as it is now, and queue the
            # work (the session's edits fsync, previews copy the state) for one drag thread,
            # which keeps every client's phases in order and skips an update a newer one of
            # the same client has made stale. The target (video, frame, key frame, joint by
            # name) is fixed when the drag starts: another client may scrub, delete the key
            # frame or edit the skeleton meanwhile, and the drag edits what was dragged or
            # nothing.
            who = ev.client.client_id if ev.client is not None else None
            if ev.phase == "start" or who not in self._drags:
                joints = self.skeleton.joints
                self._drags[who] = {"session": self.session, "frame": self.frame,
                                    "selector": self.gui.keyframes.value,
                                    "joint": joints[j] if j < len(joints) else None}
            target = self._drags[who]
            if ev.phase == "end":
                self._drags.pop(who, None)
            self._drag_seq[who] = seq = self._drag_seq.get(who, 0) + 1
            event = (ev.phase, tuple(ev.end_position), tuple(ev.client.camera.position),
                     ev.client, ev.target)
            try:
                self._dragger.submit(self._drag_step, who, target, event, seq)
            except RuntimeError:  # the studio is closing
                pass
        return on_drag

    def _drag_step(self, who, target: dict, event: tuple, seq: int) -> None:
        phase, end, cam, client, node = event
        if phase == "update" and self._drag_seq.get(who) != seq:
            return  # a newer event of this drag is queued: this preview is stale
        try:
            self._drag_apply(who, target, phase, end, cam, client, node)
        except Exception as exc:  # shown to the user, never lost in a thread
            LOG.exception("drag failed")
            self.notify("Could not do that", str(exc) or type(exc).__name__, client,
                        color="red")

    def _drag_apply(self, who, target, phase, end, cam, client, node) -> None:
        if "keyframe" not in target:  # the key frame being edited when the drag started
            spec = target["session"].keyframe_at(target["frame"], target["selector"])
            target["keyframe"] = spec["name"] if spec else None
        cam = np.asarray(cam, float)
        ray = np.asarray(end, float) - cam
        p = cam + (Z_JOINT - cam[2]) / ray[2] * ray
        x, y = self.view.to_pixel(p)
        try:
            op, args = self._drag_edit(target, x, y)
            if phase == "end":
                self.session.end_drag(op, client=who, **args)
                return
        except ValueError as exc:  # the target is gone, or the edit was refused
            self.session.cancel_drag(who)
            if phase == "end" or not target.get("told"):
                target["told"] = True
                self.notify("Edit refused", str(exc), client, color="red")
            self._draw_later(self.redraw)
            return
        if target["frame"] == self.frame:
            try:
                node.position = tuple(p)
            except Exception:  # the marker was rebuilt meanwhile (skeleton edited)
                pass
        self.session.drag(op, client=who, **args)

    def _drag_edit(self, target: dict, x: float, y: float) -> tuple[str, dict]:
        """The edit a drag of ``target`` to pixel (x, y) makes; ValueError where the target
        is gone (another video open, the key frame deleted, the joint removed)."""
        if target["session"] is not self.session:
            raise ValueError("another video was opened during the drag: nothing was changed")
        joints = self.session.skeleton.joints
        if target["joint"] not in joints:
            raise ValueError(f"{target['joint']} was removed from the skeleton during the "
                             "drag: nothing was changed")
        j = joints.index(target["joint"])
        name = target["keyframe"]
        if name is None:
            return "correct_joint", {"frame": target["frame"], "joint": j, "x": x, "y": y}
        try:
            spec = self.session.spec(name)
        except KeyError:
            spec = None
        if spec is None or spec["frame"] != target["frame"]:
            raise ValueError(f"key frame {name!r} was deleted during the drag: nothing was "
                             "changed")
        return "set_joint", {"name": name, "joint": j, "x": x, "y": y}

    def make_keyframe(self, name: str, half: str) -> None:
        joints, _ = self.frame_joints(self.frame)
        # a neutral name unless a new one is typed: the field shows the key frame last
        # visited, and taking its name ("forehand_backswing_2") would make the new key frame
        # join that stroke without the user saying so
        taken = {k["name"] for k in self.session.keyframe_specs()}
        name = name.strip() if name and name.strip() not in taken else ""
        self.session.edit("add_keyframe", frame=self.frame, name=name or f"{half}_{self.frame}",
                          half=half, joints=joints.tolist())
        self.refresh_keyframe_list()

    def promote(self) -> None:
        joints, prov = self.frame_joints(self.frame)
        sk = self.session.skeleton
        user = [j for j, p in enumerate(prov) if p == "user"]
        half = "lower" if user and all(j in sk.lower for j in user) else "upper"
        self.session.edit("promote", frame=self.frame, name=f"promoted_{self.frame}", half=half,
                          joints=joints.tolist())
        self.refresh_keyframe_list()
        self.run_matcher()

    def refresh_keyframe_list(self) -> None:
        self.gui.keyframes.options = ["(none)"] + [k["name"] for k in
                                                   self.session.keyframe_specs()]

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
                    stage_name = {"region": "following the person", "body": "head and body",
                                  "match": "matching", "chain": "locating joints",
                                  "fuse": "fusing over time"}.get(stage, stage)
                    note.body = f"{stage_name}: {done} of {total} frames"

            def partial(frames, dist, columns) -> None:
                with self.lock:
                    for c_local, c in enumerate(columns):
                        self.curves[frames, c] = dist[:, c_local]
                self.redraw_curves()

            options = PipelineOptions(prune=self.level != "transfer")
            analysis = analyse(self.session.video, library, options, workers=self.workers,
                               cache_dir=results_cache_dir(), progress=progress,
                               partial=partial, user_regions=self.session.regions())
            if note:
                note.body = "locating joints"
            result = track(analysis, library, level=self.level, workers=self.workers,
                           progress=progress)
            try:
                det = detect(analysis, library)["detections"]
            except ValueError:
                det = []
            detections = [d["frame"] for d in det]
            with self.lock:
                self.analysis, self.result, self.detections = analysis, result, detections
                self.detection_info = {d["frame"]: d for d in det}
                self.curves = np.where(np.isfinite(analysis.results.distances),
                                       analysis.results.distances, np.nan)
            self.redraw_timeline(force=True)
            self.redraw()
            if note:
                note.title = "Matching done"
                note.body = run_summary(analysis, library, redone, len(detections))
            fit = result.meta["fit"]
            if fit["verdict"] != "fits":  # said plainly, and kept until closed
                self.notify("Library does not fit" if fit["verdict"] == "does not fit" else
                            "Library fits in part", fit["message"],
                            color="red" if fit["verdict"] == "does not fit" else "yellow",
                            stay=True)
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

    # -- export --------------------------------------------------------------------------------
    def library_bytes(self) -> bytes:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "library.kfl"
            write_library(path, self.library)
            return path.read_bytes()

    def track_with_corrections(self):
        if self.result is None:
            raise ValueError("run the matcher first: there is no track to export")
        t = self.result
        joints, prov = t.joints.copy(), t.provenance.copy()
        for f, c in self.session.corrections().items():
            for j, v in c.items():
                joints[f, j, :3], joints[f, j, 3] = v, 1.0
                prov[f, j] = PROVENANCE.index("user")
        from dataclasses import replace

        return replace(t, joints=joints, provenance=prov)

    def track_bytes(self, fmt: str) -> bytes:
        w, h = self.reader.size
        suffix = {"coco": ".json", "cvat": ".xml", "csv": ".csv", "dlc": ".csv", "slp": ".slp",
                  "nwb": ".nwb", "labelstudio": ".json"}[fmt]
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"track{suffix}"
            export_track(self.track_with_corrections(), fmt, path, w, h)
            return path.read_bytes()

    def overlay_bytes(self) -> bytes:
        """The video with the track (corrections included) drawn on it, as mp4 bytes."""
        from ..render import render_track

        track = self.track_with_corrections()
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "overlay.mp4"
            render_track(self.session.video, track, path)
            return path.read_bytes()

    def close(self) -> None:
        """Save first, then stop: the snapshot is written before anything that could wait
        (a matcher run is cancelled and given a moment; its worker processes are stopped)."""
        self.cancel.set()
        # the drags already received are applied first (briefly): what a client was told it
        # did is in the project
        try:
            last = self._dragger.submit(lambda: None)
            self._dragger.shutdown(wait=False)
            last.result(timeout=0.7)
        except Exception:  # TimeoutError, or closed already
            pass
        self.session.close()
        self._drawer.shutdown(wait=False, cancel_futures=True)
        if self.job is not None:
            self.job.join(timeout=1.0)
        self.reader.close()

