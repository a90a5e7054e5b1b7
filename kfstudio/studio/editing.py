"""What a click, a drag or a rectangle on the frame does: key frames, corrections, regions.
A drag's target is fixed when it starts, and its work is done off the event loop."""

from __future__ import annotations

import numpy as np

from .panels import LOG
from .view import (
    Z_JOINT,
)


class Editing:
    """The Studio's (``studio.app``) clicks, drags and rectangles on the frame."""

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

    def swap_sides(self) -> None:
        """Left and right swapped at the current frame (``edits.op_swap_sides``): a key
        frame's joints, or the tracked frame's as corrections; the frames around a
        correction follow it, as after a drag."""
        joints, prov = self.frame_joints(self.frame)
        self.session.edit("swap_sides", frame=self.frame, shown=joints.tolist(),
                          seen=[p != "none" for p in prov])

    def make_keyframe(self, name: str, half: str) -> None:
        joints, prov = self.frame_joints(self.frame)
        # a neutral name unless a new one is typed: the field shows the key frame last
        # visited, and taking its name ("forehand_backswing_2") would make the new key frame
        # join that stroke without the user saying so
        taken = {k["name"] for k in self.session.keyframe_specs()}
        name = name.strip() if name and name.strip() not in taken else ""
        self.session.edit("add_keyframe", frame=self.frame, name=name or f"{half}_{self.frame}",
                          half=half, joints=joints.tolist(),
                          unconfirmed=copied_joints(joints, prov))
        self.refresh_keyframe_list()

    def promote(self) -> None:
        joints, prov = self.frame_joints(self.frame)
        sk = self.session.skeleton
        user = [j for j, p in enumerate(prov) if p == "user"]
        half = "lower" if user and all(j in sk.lower for j in user) else "upper"
        self.session.edit("promote", frame=self.frame, name=f"promoted_{self.frame}", half=half,
                          joints=joints.tolist(), unconfirmed=copied_joints(joints, prov))
        self.refresh_keyframe_list()
        self.run_matcher()

    def adapt_library(self) -> None:
        """The library's key frames from other videos made this video's (``kfstudio.adapt``):
        each at the frame that looks most like it, with the run's joints there, unconfirmed
        until the user checks them; the run is the user's next step."""
        from ..adapt import adapt_plan

        if self.result is None or self.analysis is None or self.result.distances.shape[1] == 0:
            raise ValueError("run the matcher first: adapting puts each key frame where this "
                             "video looks most like it, with the joints the run tracked there")
        library = self.library
        if [k.name for k in library.keyframes] != list(self.result.keyframe_names):
            raise ValueError("the key frames changed since the last run: run the matcher "
                             "again, then adapt")
        foreign = self.session.foreign_keyframes()
        if not foreign:
            raise ValueError("every key frame is this video's already: nothing to adapt")
        plan = [p for p in adapt_plan(self.analysis, library, self.result)
                if p["name"] in foreign]
        self.session.edit("adapt_keyframes", items=[
            {"replaces": p["name"], "frame": p["frame"], "joints": p["joints"].tolist()}
            for p in plan])
        self.refresh_keyframe_list()
        where = ", ".join(f"{p['name']} {p['frame']}" for p in plan)
        self.notify("Library adapted", f"{len(plan)} key frames made on this video ({where}); "
                    "their joints are the run's (rings): check each (N: next key frame), drag "
                    "what is off or press Confirm joints, then Run matcher. Undo brings the "
                    "library's key frames back.", stay=True)
        self.redraw()

    def refresh_keyframe_list(self) -> None:
        self.gui.keyframes.options = ["(none)"] + [k["name"] for k in
                                                   self.session.keyframe_specs()]


def copied_joints(joints, prov) -> list[int]:
    """The visible joints a new key frame copies from the track (not placed or corrected by
    the user): shown as unconfirmed until the user places, moves or confirms them."""
    return [j for j, p in enumerate(prov) if joints[j][2] > 0 and p not in ("user", "keyframe")]
