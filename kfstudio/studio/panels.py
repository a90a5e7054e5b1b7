"""The studio's GUI panels: widgets wired to Studio methods in a line or two each."""

from __future__ import annotations

import logging
from pathlib import Path
from types import SimpleNamespace

from . import overlays

LOG = logging.getLogger("kfstudio.studio")

HELP = """
**Mouse** — click: place the selected joint (on a key frame) or correct it (on a tracked
frame: the frames around it follow your correction a moment later); drag a joint to move
it; in *silhouette* mode click adds a vertex, alt-click deletes
the nearest; in *erase* mode drag a box to erase background edges; shift-drag sets the
region of interest (on a key frame its own; on any other frame an anchor that the region
tracker follows from, without making a key frame; its outline: green key frame, blue yours,
orange detected, yellow tracked); click the timeline under the frame to jump to a frame.
Wheel zooms, right-drag pans; the arrow at the panel's top folds it away.

**Timeline** — one lane per key frame: the distance matrix, bright where the frame is
unusually close to that key frame (robust z of its distances on this video, -3 .. +3: the
same scale for every key frame and video), grey where not computed yet; then the
detections (red, with the key frame found), the key frames (green) and your corrections
(blue), and the track's mean joint confidence (red 0 .. green 1). Under the lanes the
curves as lines: each key frame of the detected stroke, its distance over its median (1:
as close as usual), and in white the stroke's score that detection reads, red dots at its
detections; the white bar at the left is how deep a minimum must be to count. The white
line is the current frame. Arrow up / down zoom the timeline in / out about it, 0 shows the
whole video; a zoomed timeline follows the current frame.

**Keys** — J / L: previous / next frame; page up / page down: 10 frames; K: play / pause;
B / N: previous / next key frame; F / G: previous / next detection; V: worst frame by
distance; C: worst frame by confidence; X: the next frame to check (where a correction is
expected to help most: uncertain, jumpy, far from what you fixed); S: swap left and right
at this frame (a skeleton from a person filmed from the other side); arrow up / down: zoom
the timeline in / out, 0: the whole video; ctrl+Z / ctrl+shift+Z: undo / redo.

Joint colours: green key frame (a green ring: copied from the track, not confirmed yet),
yellow matched (through orange to red as its confidence
falls), blue corrected by you, violet imported from another tool
(`kfstudio studio VIDEO --track T.kft`), grey none. The legend is in the Sequence tab.
"""


# viser's shortcuts ignore key presses while a widget has the focus, and a clicked checkbox,
# button, tab or slider keeps it: the shortcuts stopped until the next click on the image
# (which places a joint). This handler, installed through an HTML widget (its image's
# onerror is the one hook viser 1.1.1 offers for client code), hands the focus back to the
# page after such clicks, and after an option of a drop-down is chosen (by click or Enter:
# choosing a joint is the most common action, and "l" then typed into the field); text and
# number fields keep it while they are typed in, Escape leaves any.
KEEP_SHORTCUTS = (
    '<img src="data:," alt="" style="display:none" onerror="'
    "if(!window.__kfKeys){window.__kfKeys=1;"
    "var sel='input[type=checkbox],button,[role=slider],[role=tab],[role=switch],"
    "[role=radio]';"
    "document.addEventListener('click',function(e){"
    "var opt=e.target&&e.target.closest&&e.target.closest('[role=option]');"
    "setTimeout(function(){var el=document.activeElement;"
    "if(el&&el!==document.body&&(opt||el.matches(sel))){el.blur();}},0);},true);"
    "document.addEventListener('keydown',function(e){var el=document.activeElement;"
    "if(!el||el===document.body){return;}"
    "if(e.key==='Escape'){el.blur();}"
    "else if(e.key==='Enter'&&el.getAttribute('aria-expanded')==='true'){"
    "setTimeout(function(){el.blur();},0);}},true);}"
    '">'
)


# viser's upload button shows its own "File uploaded successfully." when the bytes arrive,
# before the studio has read them: beside a red "Library rejected" it said the opposite. The
# studio's own notification is the outcome, so viser's is hidden as it appears.
HIDE_UPLOAD_NOTICE = (
    '<img src="data:," alt="" style="display:none" onerror="'
    "if(!window.__kfUpload){window.__kfUpload=1;"
    "new MutationObserver(function(){"
    "document.querySelectorAll('.mantine-Notification-root').forEach(function(n){"
    "if(n.textContent.indexOf('File uploaded successfully.')>=0){"
    "n.style.display='none';}});})"
    ".observe(document.body,{childList:true,subtree:true,characterData:true});}"
    '">'
)


def build_gui(studio) -> SimpleNamespace:
    gui = studio.server.gui
    g = SimpleNamespace()
    gui.add_html(KEEP_SHORTCUTS)
    gui.add_html(HIDE_UPLOAD_NOTICE)
    tabs = gui.add_tab_group()
    with tabs.add_tab("Sequence"):
        if len(studio.videos) > 1:
            g.video = gui.add_dropdown("Video", studio.videos, initial_value=studio.videos[0])
            g.video.on_update(guard(studio, lambda _: _switch_video(studio, g)))
        g.frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
        g.frame.on_update(guard(studio, lambda _: studio.go(int(g.frame.value))))
        row = gui.add_button_group("Step", ["-10", "-1", "+1", "+10"])
        row.on_click(guard(studio, lambda ev: studio.step(int(ev.target.value))))
        g.play = gui.add_checkbox("Play", False)
        g.play.on_update(guard(studio, lambda _: _play(studio, g)))
        jumps = gui.add_button_group("Key frame", ["prev", "next"])
        jumps.on_click(guard(studio, lambda ev: studio.jump("keyframe", _sign(ev))))
        dets = gui.add_button_group("Detection", ["prev", "next"])
        dets.on_click(guard(studio, lambda ev: studio.jump("detection", _sign(ev))))
        check = gui.add_button("Next frame to check (X)")
        check.on_click(guard(studio, lambda _: studio.jump("suggest")))
        worst = gui.add_button_group("Worst", ["distance", "confidence"])
        worst.on_click(guard(studio, lambda ev: studio.jump(f"worst-{ev.target.value}")))
        g.readout = gui.add_markdown("")
        g.run = gui.add_button("Run matcher")
        g.run.on_click(guard(studio, lambda ev: studio.run_matcher(ev.client)))
        g.cancel = gui.add_button("Cancel", disabled=True)
        g.cancel.on_click(guard(studio, lambda _: studio.cancel.set()))
        # a library made on another person: its key frames re-made on this video (rings to
        # check), the step from "does not fit" to the video's own key frames
        g.adapt = gui.add_button("Adapt the library to this video")
        g.adapt.on_click(guard(studio, lambda _: studio.adapt_library()))
        g.progress = gui.add_progress_bar(0.0)
        # off by default: on a player they cover him, on a net they carpet the region
        g.show_edges = gui.add_checkbox("Edge points", False)
        g.show_field = gui.add_checkbox("Correspondence field", False)
        g.show_quads = gui.add_checkbox("Head/body quadrangles", True)
        for box in (g.show_edges, g.show_field, g.show_quads):
            box.on_update(guard(studio, lambda _: studio.redraw()))
        with gui.add_folder("Legend"):
            g.legend = gui.add_html(overlays.legend_html())
    with tabs.add_tab("Key frames"):
        g.keyframes = gui.add_dropdown("Key frame", ["(none)"])
        g.keyframes.on_update(guard(studio, lambda _: _goto_keyframe(studio, g)))
        g.name = gui.add_text("Name", "")  # empty: key_FRAME
        g.half = gui.add_dropdown("Body half", ["upper", "lower", "whole"])
        g.make = gui.add_button("Make key frame from this frame")
        g.make.on_click(guard(studio, lambda _: studio.make_keyframe(g.name.value, g.half.value)))
        rename = gui.add_button("Rename / set half")
        rename.on_click(guard(studio, lambda _: _rename(studio, g)))
        delete = gui.add_button("Delete key frame")
        delete.on_click(guard(studio, lambda _: _delete(studio)))
        g.mode = gui.add_dropdown("Mode", ["joints", "silhouette", "erase"])
        g.joint = gui.add_dropdown("Joint", list(studio.skeleton.joints))
        toggle = gui.add_button("Toggle joint visibility")
        toggle.on_click(guard(studio, lambda _: _toggle(studio, g)))
        confirm = gui.add_button("Confirm joints")
        confirm.on_click(guard(studio, lambda _: _confirm(studio)))
        close = gui.add_button("Close silhouette")
        close.on_click(guard(studio, lambda _: _close(studio)))
        promote = gui.add_button("Promote frame to key frame")
        promote.on_click(guard(studio, lambda _: studio.promote()))
        g.undo = gui.add_button("Undo")
        g.undo.on_click(guard(studio, lambda _: _undo(studio)))
        g.redo = gui.add_button("Redo")
        g.redo.on_click(guard(studio, lambda _: _undo(studio, redo=True)))
    with tabs.add_tab("Skeleton"):
        gui.add_markdown("Your own points: the selected point is the **Joint** of the Key "
                         "frames tab. A new point is linked to it and starts unplaced on "
                         "every key frame; removing a point drops it everywhere.")
        g.point_name = gui.add_text("Point name", "")
        g.point_group = gui.add_dropdown("Group", ["upper", "lower"])
        add = gui.add_button("Add point (linked to the selected joint)")
        add.on_click(guard(studio, lambda _: studio.session.edit(
            "add_joint", name=g.point_name.value, parent=g.joint.value,
            group=g.point_group.value)))
        ren = gui.add_button("Rename the selected joint")
        ren.on_click(guard(studio, lambda _: studio.session.edit(
            "rename_joint", name=g.joint.value, new_name=g.point_name.value)))
        rem = gui.add_button("Remove the selected joint")
        rem.on_click(guard(studio, lambda _: studio.session.edit("remove_joint",
                                                                 name=g.joint.value)))
        g.other_joint = gui.add_dropdown("Other point", list(studio.skeleton.joints))
        links = gui.add_button_group("Line to the other point", ["link", "unlink"])
        links.on_click(guard(studio, lambda ev: studio.session.edit(
            "link_joints", a=g.joint.value, b=g.other_joint.value,
            linked=ev.target.value == "link")))
    with tabs.add_tab("Files"):
        lib = gui.add_button("Download library (.kfl)")
        lib.on_click(guard(studio, lambda ev: _download(ev, "library.kfl", studio.library_bytes)))
        for fmt, name, label in (
                ("coco", "track_coco.json", "COCO"), ("cvat", "track_cvat.xml", "CVAT"),
                ("csv", "track.csv", "CSV"), ("dlc", "track_dlc.csv", "DeepLabCut CSV"),
                ("slp", "track.slp", "SLEAP .slp"), ("nwb", "track.nwb", "NWB"),
                ("labelstudio", "track_labelstudio.json", "Label Studio")):
            b = gui.add_button(f"Download track ({label})")
            b.on_click(guard(studio, lambda ev, f=fmt, n=name: _download(
                ev, n, lambda: studio.track_bytes(f))))
        video = gui.add_button("Download video with the skeleton (.mp4)")
        video.on_click(guard(studio, lambda ev: _download_video(studio, ev)))
        up = gui.add_upload_button("Upload library", mime_type="*/*")
        up.on_upload(guard(studio, lambda ev: _upload(studio, ev)))
    with tabs.add_tab("Help"):
        gui.add_markdown(HELP)
    _hotkeys(studio, gui, g)
    return g


def guard(studio, fn):
    """``fn`` as a callback whose errors reach the browser: a refused edit or bad input as a
    notification with its message, anything unexpected also with its traceback in the log."""
    import inspect

    def report(ev, exc: Exception) -> None:
        client = getattr(ev, "client", None)
        if not isinstance(exc, ValueError | KeyError | FileNotFoundError):
            LOG.exception("studio callback failed")
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        studio.notify("Could not do that", f"{msg or type(exc).__name__}", client, color="red")

    if inspect.iscoroutinefunction(fn):
        async def handler(ev):
            try:
                await fn(ev)
            except Exception as exc:
                report(ev, exc)
    else:
        def handler(ev):
            try:
                fn(ev)
            except Exception as exc:
                report(ev, exc)
    return handler


def _sign(ev) -> int:
    return 1 if ev.target.value == "next" else -1


def _switch_video(studio, g) -> None:
    current = studio.session.video
    if g.video.value == current:
        return
    try:
        studio.open_video(g.video.value)
    except Exception:
        g.video.value = current  # the selector shows the video that is still open
        raise


def _hotkeys(studio, gui, g) -> None:
    keys = [("Previous frame", "J", None, lambda: studio.step(-1)),
            ("Next frame", "L", None, lambda: studio.step(1)),
            ("Back 10 frames", "pageup", None, lambda: studio.step(-10)),
            ("Forward 10 frames", "pagedown", None, lambda: studio.step(10)),
            ("Play / pause", "K", None, lambda: setattr(g.play, "value", not g.play.value)),
            ("Previous key frame", "B", None, lambda: studio.jump("keyframe", -1)),
            ("Next key frame", "N", None, lambda: studio.jump("keyframe", 1)),
            ("Previous detection", "F", None, lambda: studio.jump("detection", -1)),
            ("Next detection", "G", None, lambda: studio.jump("detection", 1)),
            ("Worst frame by distance", "V", None, lambda: studio.jump("worst-distance")),
            ("Worst frame by confidence", "C", None, lambda: studio.jump("worst-confidence")),
            ("Next frame to check", "X", None, lambda: studio.jump("suggest")),
            ("Swap left and right here", "S", None, studio.swap_sides),
            ("Zoom the timeline in", "arrowup", None, lambda: studio.zoom_timeline(0.5)),
            ("Zoom the timeline out", "arrowdown", None, lambda: studio.zoom_timeline(2.0)),
            ("The whole video in the timeline", "0", None, lambda: studio.zoom_timeline(None)),
            ("Undo", "Z", "cmd/ctrl", lambda: _undo(studio)),
            ("Redo", "Z", "cmd/ctrl+shift", lambda: _undo(studio, redo=True))]
    for label, key, mod, fn in keys:
        cmd = gui.add_command(label, hotkey=key, modifier=mod)
        cmd.on_trigger(guard(studio, lambda _, f=fn: f()))


def _play(studio, g) -> None:
    import threading
    import time

    def loop() -> None:
        while g.play.value and studio.frame < len(studio.reader) - 1:
            studio.step(1)
            time.sleep(1 / 25)
        g.play.value = False

    if g.play.value:
        threading.Thread(target=loop, daemon=True).start()


def _goto_keyframe(studio, g) -> None:
    name = g.keyframes.value
    for k in studio.session.keyframe_specs():
        if k["name"] == name:
            g.name.value, g.half.value = k["name"], k["half"] or "upper"
            if k["frame"] >= 0 and k["frame"] != studio.frame:
                studio.go(k["frame"])
            else:
                studio.redraw()  # the other key frame of this frame: edit that one


def _keyframe_here(studio, action: str) -> dict:
    """The key frame being edited, or a ValueError the guard shows: every button answers."""
    spec = studio.current_keyframe()
    if spec is None:
        raise ValueError(f"frame {studio.frame} is not a key frame, so there is nothing to "
                         f"{action}: make one with \"Make key frame from this frame\"")
    return spec


def _rename(studio, g) -> None:
    spec = _keyframe_here(studio, "rename")
    if g.name.value != spec["name"]:
        studio.session.edit("rename_keyframe", name=spec["name"], new_name=g.name.value)
    studio.session.edit("set_half", name=g.name.value, half=g.half.value)
    studio.refresh_keyframe_list()


def _confirm(studio) -> None:
    spec = _keyframe_here(studio, "confirm")
    if not spec.get("unconfirmed"):
        raise ValueError(f"every joint of {spec['name']!r} is confirmed already")
    studio.session.edit("confirm_joints", name=spec["name"])


def _delete(studio) -> None:
    spec = _keyframe_here(studio, "delete")
    studio.session.edit("remove_keyframe", name=spec["name"])
    studio.refresh_keyframe_list()
    studio.notify("Key frame deleted", f"{spec['name']} (undo brings it back)")


def _toggle(studio, g) -> None:
    spec = _keyframe_here(studio, "toggle")
    j = studio.session.skeleton.index(g.joint.value)
    studio.session.edit("toggle_visible", name=spec["name"], joint=j)


def _close(studio) -> None:
    spec = _keyframe_here(studio, "close")
    studio.session.edit("close_silhouette", name=spec["name"])


def _undo(studio, redo: bool = False) -> None:
    """Undo (or redo) one step and say what it was, or that there was nothing."""
    what = studio.session.redo() if redo else studio.session.undo()
    word = "Redid" if redo else "Undid"
    if what is None:
        studio.notify("Nothing to redo" if redo else "Nothing to undo",
                      "nothing was undone" if redo else "the history is empty")
    else:
        studio.notify(word, what)


def _download_video(studio, ev) -> None:
    """The track drawn on the video: it takes a while, so the client is told it is coming."""
    note = ev.client.add_notification("Rendering the video", "drawing the skeleton on every "
                                      "frame", loading=True, with_close_button=False)
    try:
        _download(ev, f"{Path(studio.session.video).stem}_skeleton.mp4", studio.overlay_bytes)
    finally:
        note.remove()


def _download(ev, name: str, make) -> None:
    try:
        data = make()
    except ValueError as exc:
        ev.client.add_notification("Nothing to download", str(exc), auto_close_seconds=5.0)
        return
    ev.client.send_file_download(name, data, save_immediately=True)


def _upload(studio, ev) -> None:
    f = ev.target.value
    try:
        names = studio.session.import_library(f.content)
    except Exception as exc:  # any failure is this upload's one outcome, nothing is kept
        if not isinstance(exc, ValueError):
            LOG.exception("library upload failed")
        ev.client.add_notification("Library rejected", f"{f.name}: {exc}", color="red",
                                   auto_close_seconds=15.0)
        return
    studio.refresh_keyframe_list()
    ev.client.add_notification("Library uploaded", f"{len(names)} key frames from {f.name}",
                               auto_close_seconds=4.0)
