"""The viser studio: thin callbacks that call the Session and redraw the view."""

from __future__ import annotations

import tempfile
import threading
import time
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
from ..track.pipeline import PipelineOptions, frame_edges
from ..track.suggest import suggest_frame
from .panels import LOG, build_gui, guard
from .session import Session, as_array
from .view import (
    FOV,
    SCALE,
    STRIP_GAP,
    STRIP_HEIGHT,
    Z_JOINT,
    View,
    box_segments,
    colormap,
    polyline_segments,
    skeleton_segments,
)

# the region's outline says where it came from
REGION_COLOURS = {"keyframe": (40, 220, 40), "user": (60, 140, 255), "detected": (255, 160, 0),
                  "tracked": (255, 255, 0), "template": (160, 160, 160), "none": (160, 160, 160)}
PROV_COLOURS = {"none": (128, 128, 128), "keyframe": (40, 220, 40), "matched": (255, 80, 60),
                "user": (60, 160, 255), "imported": (255, 170, 0)}
CURVE_COLOURS = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
                 (145, 30, 180), (70, 240, 240), (240, 50, 230)]


class Cancelled(Exception):
    pass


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
        self.lock = threading.RLock()
        self.job: threading.Thread | None = None
        self.cancel = threading.Event()
        server.scene.configure_environment_map(None)
        self.gui = build_gui(self)
        self.open_video(self.videos[0])

    # -- video and session ---------------------------------------------------------------------
    def open_video(self, path: str) -> None:
        """Switch to ``path``: the new video and its project are opened first, and the old
        ones are closed only when that worked (a bad video leaves the current one open)."""
        with self.lock:
            reader = open_video(path)  # VideoError for a bad file: nothing has changed yet
            project = (Path(self.project_root) / Path(path).stem if self.project_root
                       else None)
            try:
                session = Session(path, project, skeleton=self.skeleton)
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
            self._edges_cache: dict = {}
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

    def notify(self, title: str, body: str, client=None, color: str | None = None) -> None:
        """A notification for ``client`` (or every client connected)."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            c.add_notification(title, body, color=color, auto_close_seconds=8.0)

    def image_of(self, t: int) -> np.ndarray:
        return self.reader[int(t)]

    def _build_scene(self) -> None:
        sc = self.server.scene
        v = self.view
        self.image_node = sc.add_image("/frame", self.reader[0][:, :, ::-1], v.w / SCALE,
                                       v.h / SCALE, format="jpeg", jpeg_quality=85)
        empty = np.zeros((0, 2, 3), np.float32)
        self.n_skeleton = sc.add_line_segments("/overlay/skeleton", empty, colors=(0, 255, 0),
                                               thickness=3.0, thickness_units="screen")
        self.n_roi = sc.add_line_segments("/overlay/roi", empty, colors=(255, 255, 0),
                                          thickness=1.5, thickness_units="screen")
        self.n_quads = sc.add_line_segments("/overlay/quads", empty, colors=(0, 255, 255),
                                            thickness=1.5, thickness_units="screen")
        self.n_sil = sc.add_line_segments("/overlay/silhouette", empty, colors=(255, 0, 255),
                                          thickness=2.0, thickness_units="screen")
        self.n_field = sc.add_line_segments("/overlay/field", empty, colors=(255, 200, 0),
                                            thickness=1.0, thickness_units="screen")
        self.n_edges = sc.add_point_cloud("/overlay/edges", np.zeros((0, 3), np.float32),
                                          colors=(255, 0, 255), point_size=0.025,
                                          point_shape="circle", precision="float32")
        self.n_curves = sc.add_line_segments("/strip/curves", empty, colors=(200, 200, 200),
                                             thickness=1.5, thickness_units="screen")
        self.n_marker = sc.add_line_segments("/strip/marker", empty, colors=(255, 255, 255),
                                             thickness=2.0, thickness_units="screen")
        self.n_detections = sc.add_line_segments("/strip/detections", empty,
                                                 colors=(255, 60, 60), thickness=3.0,
                                                 thickness_units="screen")
        self.n_strip_bg = sc.add_line_segments("/strip/frame", box_segments(
            v, (0, v.h + STRIP_GAP * SCALE, v.w, v.h + (STRIP_GAP + STRIP_HEIGHT) * SCALE)),
            colors=(90, 90, 90), thickness=1.0, thickness_units="screen")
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
        for j in range(len(self.session.skeleton.joints)):
            node = self.server.scene.add_icosphere(f"/joints/j{j}", radius=0.035,
                                                   color=(255, 80, 60),
                                                   position=(0, 0, Z_JOINT), visible=False)
            node.on_drag("left")(guard(self, self._drag_handler(j)))
            self.joint_nodes.append(node)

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
            self.gui.joint.options = list(sk.joints)
            if hasattr(self.gui, "other_joint"):
                self.gui.other_joint.options = list(sk.joints)
            self.notify("Skeleton changed", f"{len(sk.joints)} points; run the matcher again "
                        "to track them")
        self.redraw()

    def reset_camera(self, client) -> None:
        pos, look = self.view.camera_pose()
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
        """Update the image and every overlay for the current frame; returns seconds taken."""
        t0 = time.perf_counter()
        with self.lock:
            t, v, sk = self.frame, self.view, self.session.skeleton
            image = self.reader[t]
            joints, prov = self.frame_joints(t)
            spec = self.current_keyframe()
            with self.server.atomic():
                self.image_node.image = image[:, :, ::-1]
                for j, node in enumerate(self.joint_nodes):
                    seen = joints[j, 2] > 0
                    node.visible = bool(seen)
                    if seen:
                        node.position = tuple(v.to_world(joints[j, :2], Z_JOINT))
                        node.color = PROV_COLOURS[prov[j]]
                self.n_skeleton.points = skeleton_segments(v, joints, sk.edges)
                box = self._box(t, spec)
                self.n_roi.points = box_segments(v, box) if box is not None else np.zeros(
                    (0, 2, 3), np.float32)
                self.n_roi.colors = np.tile(np.array(REGION_COLOURS[self._box_source(t, spec)],
                                                     np.uint8), (len(self.n_roi.points), 2, 1))
                self.n_quads.points = self._quad_segments(t)
                self.n_sil.points = (polyline_segments(v, spec["silhouette"], spec["closed"])
                                     if spec else np.zeros((0, 2, 3), np.float32))
                self.n_edges.points = self._edge_points(t, image, box)
                self.n_field.points = self._field(t, image)
                self.n_marker.points = v.marker(t)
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
        if not np.isfinite(q).all():
            return np.zeros((0, 2, 3), np.float32)
        return np.concatenate([polyline_segments(self.view, q[r], True) for r in range(2)])

    def _edge_points(self, t, image, box):
        if not self.gui.show_edges.value or box is None:
            return np.zeros((0, 3), np.float32)
        key = (t, tuple(np.round(box, 1)))
        if key not in self._edges_cache:
            if len(self._edges_cache) > 64:
                self._edges_cache.clear()
            e = edges_from_image(image, box, region="whole", step=4)
            self._edges_cache[key] = self.view.to_world(e.points).astype(np.float32)
        return self._edges_cache[key]

    def _field(self, t, image):
        """Lines from the chosen key frame's points to their matches in this frame."""
        empty = np.zeros((0, 2, 3), np.float32)
        if not self.gui.show_field.value or self.result is None or not len(self.result.halves):
            return empty
        k = int(self.result.chosen[t, 0])
        if k < 0:
            return empty
        lib = self.library
        key = lib.keyframes[k]
        opts = PipelineOptions(prune=False)
        matcher = opts.make_matcher()
        edges = frame_edges(image, self.analysis.boxes[t], key.half, key.step)
        m = matcher.match(matcher.prepare_many([key.edges])[0], edges)
        if not m:
            return empty
        a = key.edges.points[m.pairs[:, 0]]
        b = edges.points[m.pairs[:, 1]]
        return self.view.to_world(np.stack([a, b], axis=1)).astype(np.float32)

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
        d = self.detection_info.get(t)
        if d is not None:
            extra = (f", score {d['score']:.1f} (robust z; <= -2 counts), speed "
                     f"x{d['speed']:.2f}" if "speed" in d else "")
            lines.append(f"detected **{d['keyframe']}**{extra}")
        if self.analysis is not None:
            r = self.analysis.regions
            lines.append(f"region: {r.source_names()[t]}, confidence "
                         f"{float(r.confidence[t]):.2f}")
            if self.analysis.results.n_edges[t].max() == 0:
                lines.append("**no edge points in the region**: no distance on this frame")
        if "user" in prov:
            lines.append(f"{prov.count('user')} joints corrected by you")
        return "  \n".join(lines)

    def redraw_curves(self) -> None:
        with self.lock:
            segs, cols = [], []
            for c in range(self.curves.shape[1]):
                s = self.view.curve_segments(self.curves[:, c])
                segs.append(s)
                cols.append(np.tile(np.array(CURVE_COLOURS[c % len(CURVE_COLOURS)], np.uint8),
                                    (len(s), 2, 1)))
            if segs:
                self.n_curves.points = np.concatenate(segs)
                self.n_curves.colors = np.concatenate(cols)
            det = [self.view.marker(f)[0] for f in self.detections]
            self.n_detections.points = (np.array(det, np.float32) if det
                                        else np.zeros((0, 2, 3), np.float32))
            if np.isfinite(self.curves).any():
                m = colormap(self.curves.T)
                self.gui.matrix.image = np.kron(m, np.ones((8, 1, 1), np.uint8))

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
            cam = np.asarray(ev.client.camera.position, float)
            ray = np.asarray(ev.end_position, float) - cam
            p = cam + (Z_JOINT - cam[2]) / ray[2] * ray
            x, y = self.view.to_pixel(p)
            spec = self.current_keyframe()
            if spec:
                op, args = "set_joint", {"name": spec["name"], "joint": j, "x": x, "y": y}
            else:
                op, args = "correct_joint", {"frame": self.frame, "joint": j, "x": x, "y": y}
            who = ev.client.client_id if ev.client is not None else None
            if ev.phase == "end":
                try:
                    self.session.end_drag(op, client=who, **args)
                except ValueError as exc:  # e.g. the key frame was deleted by another client
                    self.notify("Edit refused", str(exc), ev.client, color="red")
                    self.redraw()
            else:
                ev.target.position = tuple(p)
                self.session.drag(op, client=who, **args)
        return on_drag

    def make_keyframe(self, name: str, half: str) -> None:
        joints, _ = self.frame_joints(self.frame)
        # a neutral name unless one is typed (the field shows the frame's own key frame: a
        # second one here, for the other half, gets its own name rather than "NAME_2")
        taken = {k["name"] for k in self.session.keyframes_at(self.frame)}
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
            self.curves = np.full((n, len(library.keyframes)), np.nan)

            def progress(stage, done, total) -> None:
                if self.cancel.is_set():
                    raise Cancelled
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
            self.redraw_curves()
            self.redraw()
            if note:
                empty = len(analysis.empty_frames())
                note.title = "Matching done"
                note.body = (f"{len(detections)} detections; {empty} frames without edge "
                             "points in the region" if empty else f"{len(detections)} detections")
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
        suffix = {"coco": ".json", "cvat": ".xml", "csv": ".csv", "dlc": ".csv"}[fmt]
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"track{suffix}"
            export_track(self.track_with_corrections(), fmt, path, w, h)
            return path.read_bytes()

    def close(self) -> None:
        """Save first, then stop: the snapshot is written before anything that could wait
        (a matcher run is cancelled and given a moment; its worker processes are stopped)."""
        self.cancel.set()
        self.session.close()
        if self.job is not None:
            self.job.join(timeout=1.0)
        self.reader.close()

