"""The viser studio: thin callbacks that call the Session and redraw the view.

One Studio per server, made of the parts a change touches, each its own module:
``drawing`` (the frame, its overlays, the readout, the timeline), ``navigation`` (frames,
key frames, detections, what to check next), ``editing`` (clicks, drags, rectangles, key
frames), ``matcher_job`` (the background run), ``corrected`` (corrections fused into the
track near them), ``prefetch`` (display frames read ahead) and ``downloads`` (the Files
tab). This module
opens videos and their sessions, builds the scene and follows edits; ``panels`` wires the
widgets, ``access`` decides who may connect, ``serve`` starts and stops it."""

from __future__ import annotations

import asyncio
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import viser

from ..io.library import read_library
from ..io.track import read_track
from ..io.video import open_video
from ..model import PROVENANCE, Skeleton
from . import overlays
from .corrected import CorrectionFusion
from .downloads import Downloads
from .drawing import Drawing
from .editing import Editing
from .edits import as_array
from .matcher_job import MatcherJob
from .navigation import Navigation
from .panels import build_gui, guard
from .prefetch import DisplayFrames
from .session import Session, safe_stem
from .view import FOV, SCALE, Z_JOINT, View

DRAIN_SECONDS = 5.0  # the longest a stop waits for the drags already received (close)


def _on_event_loop() -> bool:
    """Whether this runs on an asyncio loop (viser's, for an async callback)."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


class Studio(Drawing, Navigation, Editing, MatcherJob, CorrectionFusion, Downloads):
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
        # frames the full run has matched since a first pass was shown (matcher_job), or None
        self.refined: np.ndarray | None = None
        self._shown_id = 0  # the frame image last sent (drawing._show_image sharpens it)
        # redraws asked for on the event loop (drag previews) run here, one at a time
        self._drawer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kfstudio-draw")
        # every drag's work, in the order its events came (see _drag_handler)
        self._dragger = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kfstudio-drag")
        self._drag_seq: dict = {}
        self._init_corrections()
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
                self.prefetched.close()
            self.reader, self.session = reader, session
            # the display frames read ahead in order (a jump is then a look-up, not a
            # decode from the key frame before it)
            self.prefetched = DisplayFrames(path, self.display_image, busy=self._matcher_busy)
            self.session.listeners.append(self._on_edit)
            self.skeleton = self.session.skeleton
            w, h = self.reader.size
            self.view = View(w, h, len(self.reader))
            self.frame = 0
            self.analysis = None
            self.set_track(self.imported if self.imported is not None
                           and self.imported.n_frames == len(reader) else None)
            self.detections: list[int] = []
            self.detection_info: dict[int, dict] = {}
            self.stroke: dict = {}  # detect's output: the stroke's score curve and depth
            self.window: tuple[int, int] | None = None  # the timeline's frames (None: all)
            self.curves = np.full((len(self.reader), 0), np.nan)
            self.curve_names: list[str] = []
            self.refined = None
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

    def _matcher_busy(self) -> bool:
        return self.job is not None and self.job.is_alive()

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
        # 3 px: at 1.5 the region's colours (detected orange, tracked yellow) looked alike
        self.n_roi = sc.add_line_segments("/overlay/roi", empty, colors=(255, 255, 0),
                                          thickness=3.0, thickness_units="screen")
        self.n_quads = sc.add_line_segments("/overlay/quads", empty, colors=(0, 255, 255),
                                            thickness=1.5, thickness_units="screen")
        self.n_sil = sc.add_line_segments("/overlay/silhouette", empty,
                                          colors=overlays.SILHOUETTE, thickness=2.0,
                                          thickness_units="screen")
        self.n_field = sc.add_line_segments("/overlay/field", empty,
                                            colors=overlays.FIELD_AGREE, thickness=2.5,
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
        sc.on_click()(self._in_edit_order(self._on_click))
        sc.on_click(modifier="alt")(self._in_edit_order(self._on_alt_click))
        sc.on_rect_select()(self._in_edit_order(self._on_rect))
        sc.on_rect_select(modifier="shift")(self._in_edit_order(self._on_shift_rect))

    def _in_edit_order(self, fn):
        """A callback that hands ``fn(event)`` to the edit thread the drags use: clicks and
        rectangles are applied one at a time in the order they came, each with the state the
        one before left (the joint a click advanced to), and the ones received are applied
        before the studio stops (viser's own pool dropped them: 299 of 300 clicks sent just
        before Ctrl+C were lost)."""
        guarded = guard(self, fn)

        async def handler(ev) -> None:
            try:
                self._dragger.submit(guarded, ev)
            except RuntimeError:  # the studio is closing
                pass
        return handler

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
                self.analysis = None
                self.set_track(None)
                self.curves = np.full((len(self.reader), 0), np.nan)
                self.curve_names = []
            self.gui.joint.options = list(sk.joints)
            if hasattr(self.gui, "other_joint"):
                self.gui.other_joint.options = list(sk.joints)
            self.notify("Skeleton changed", f"{len(sk.joints)} points; run the matcher again "
                        "to track them")
        self.follow_corrections()  # the frames near a changed correction follow it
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
            copied = set(spec.get("unconfirmed", []))
            return as_array(spec["joints"]), ["unconfirmed" if j in copied else "keyframe"
                                              for j in range(len(sk.joints))]
        joints = np.zeros((len(sk.joints), 3))
        prov = ["none"] * len(sk.joints)
        if self.result is not None:
            joints = self.result.joints[t, :, :3].astype(np.float64)
            prov = [PROVENANCE[p] for p in self.result.provenance[t]]
        for j, v in self.session.corrections().get(t, {}).items():
            joints[j], prov[j] = v, "user"
        return joints, prov

    def close(self) -> None:
        """Save first, then stop: the snapshot is written before anything that could wait
        (a matcher run is cancelled and given a moment; its worker processes are stopped)."""
        self.cancel.set()
        with self.lock:
            self._shown_id = -1  # no frame is sharpened after this (drawing._show_image)
        # the drags already received are applied first: what a client was told it did is in
        # the project. The wait lasts as long as the queue, capped at DRAIN_SECONDS: 0.7 s
        # applied only 180 of 300 queued clicks on a loaded 2-core machine
        try:
            last = self._dragger.submit(lambda: None)
            self._dragger.shutdown(wait=False)
            last.result(timeout=DRAIN_SECONDS)
        except Exception:  # TimeoutError, or closed already
            pass
        self.session.close()
        self._drawer.shutdown(wait=False, cancel_futures=True)
        self._close_corrections()
        if self.job is not None:
            self.job.join(timeout=1.0)
        self.prefetched.close()
        self.reader.close()

