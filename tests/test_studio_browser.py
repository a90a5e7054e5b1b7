"""The studio end to end in a real browser: Debian's chromium through Playwright.

Skipped, with the reason, where chromium or the playwright package is missing. Screenshots
of the main views are saved under $KFSTUDIO_SCREENSHOTS when it is set, else in the system's
temporary directory (kfstudio-screenshots/); never in the checkout.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None,
                                reason="no chromium on this machine (apt-get install chromium)")
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is absent")

ARTIFACTS = Path(os.environ.get("KFSTUDIO_SCREENSHOTS")
                 or Path(tempfile.gettempdir()) / "kfstudio-screenshots")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def wait_until(fn, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if fn():
                return True
        except Exception:
            pass
        time.sleep(0.1)
    return False


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from kfstudio.analysis import library_from_truth
    from kfstudio.cli import main
    from kfstudio.io.library import write_library

    out = tmp_path_factory.mktemp("studio")
    assert main(["synth", "--out", str(out), "--seconds", "3", "--seed", "9",
                 "--strokes", "F", "--size", "320x240"]) == 0
    lib = library_from_truth(out / "video.mp4", out / "truth.json", out / "masks.npz",
                             [("start", 20, "upper"), ("mid", 30, "upper")])
    write_library(out / "lib.kfl", lib)
    return out


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def start_studio(clip, project):
    from kfstudio.studio.serve import start

    return start([str(clip / "video.mp4")], library=str(clip / "lib.kfl"), project=project,
                 port=0, workers=1, level="prune")


@pytest.fixture()
def studio(clip, tmp_path):
    server, st = start_studio(clip, tmp_path / "project")
    yield server, st
    st.close()
    server.stop()


def camera_settled(server, st) -> bool:
    clients = list(server.get_clients().values())
    # looking along +z with y down is the identity rotation in viser's camera convention
    return bool(clients) and all(np.allclose(c.camera.position, st.camera_pose_for(c)[0],
                                             atol=1e-3)
                                 and abs(abs(c.camera.wxyz[0]) - 1) < 1e-4 for c in clients)


PAGES: list = []  # the pages a test opened: closed after it (close_pages)


@pytest.fixture(autouse=True)
def close_pages():
    """Each test's pages closed when it ends: a module's pages left open (each with its WebGL
    context) slowed the later tests' start-up until one timed out in CI."""
    yield
    while PAGES:
        try:
            PAGES.pop().close()
        except Exception:
            pass


def _wait_or_reload(page, condition: str) -> None:
    try:
        page.wait_for_function(condition, timeout=30_000)
    except Exception:
        # a loaded headless chromium has been seen (in CI) to leave the 3D view without its
        # camera or scene for 30 s; what a user would do, reload, then wait longer
        page.reload()
        page.wait_for_function(condition, timeout=60_000)


def connect(browser, port, server=None, st=None):
    page = browser.new_page(viewport={"width": 1280, "height": 720}, accept_downloads=True)
    PAGES.append(page)
    page.goto(st.url if st is not None else f"http://127.0.0.1:{port}/")
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')",
                           timeout=30_000)
    _wait_or_reload(page, "() => window.__viserMutable && window.__viserMutable.camera")
    _wait_or_reload(page, "() => window.__viserMutable && "
                          "window.__viserMutable.nodeRefFromName['/frame']")
    warn = page.locator(".mantine-Notification-root", has_text="Software WebGL")
    try:
        warn.wait_for(timeout=3_000)
        warn.locator("button").first.click()
    except Exception:
        pass
    time.sleep(0.5)
    if server is not None:
        if not wait_until(lambda: camera_settled(server, st)):
            # a loaded headless browser has been seen to end its start-up with another pose
            # than the one sent; what a user would do (or any later fit) sets it again
            for client in server.get_clients().values():
                st.reset_camera(client)
        assert wait_until(lambda: camera_settled(server, st)), [
            (c.camera.position, c.camera.wxyz) for c in server.get_clients().values()]
        time.sleep(0.5)
    return page


def world_on_screen(page, server, point):
    """Page pixel of a scene point, from the browser's camera as the server knows it."""
    from viser import transforms

    cam = next(iter(server.get_clients().values())).camera
    rot = transforms.SO3(np.asarray(cam.wxyz)).as_matrix()
    p = rot.T @ (np.asarray(point, float) - np.asarray(cam.position, float))
    tan_v = np.tan(cam.fov / 2)
    sx = (p[0] / p[2] / (tan_v * cam.aspect) + 1) / 2
    sy = (p[1] / p[2] / tan_v + 1) / 2
    r = page.evaluate("() => { const r = window.__viserMutable.canvas.getBoundingClientRect();"
                      " return [r.left, r.top, r.width, r.height]; }")
    return r[0] + sx * r[2], r[1] + sy * r[3]


def pixel_on_screen(page, st, u, v, z=0.0):
    return world_on_screen(page, st.server, st.view.to_world((u, v), z))


def shot(page, name):
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"))


def test_click_places_a_joint_drag_moves_it_and_undo_reverts(browser, studio):
    server, st = studio
    page = connect(browser, server.get_port(), server, st)
    st.go(20)  # the key frame "start"
    st.gui.joint.value = "head"
    assert wait_until(lambda: st.gui.readout.content.startswith("**frame 20**"))
    page.wait_for_timeout(1500)
    shot(page, "key-frame")
    u, v = 150.0, 60.0
    page.mouse.click(*pixel_on_screen(page, st, u, v))
    assert wait_until(lambda: np.allclose(st.session.spec("start")["joints"][0][:2], (u, v),
                                          atol=1.0)), st.session.spec("start")["joints"][0]
    # drag the head marker to another pixel
    page.wait_for_timeout(300)
    hx, hy = st.session.spec("start")["joints"][0][:2]
    sx, sy = pixel_on_screen(page, st, hx, hy, -0.02)
    tx, ty = pixel_on_screen(page, st, 180.0, 80.0)
    page.mouse.move(sx, sy)
    page.mouse.down()
    page.mouse.move(tx, ty, steps=15)
    page.mouse.up()
    assert wait_until(lambda: np.allclose(st.session.spec("start")["joints"][0][:2],
                                          (180.0, 80.0), atol=2.0)), \
        st.session.spec("start")["joints"][0]
    # undo in the browser: the drag is one step back to the click
    page.get_by_role("tab", name="Key frames").click()
    page.get_by_role("button", name="Undo").click()
    assert wait_until(lambda: np.allclose(st.session.spec("start")["joints"][0][:2], (u, v),
                                          atol=1.0))
    shot(page, "after-undo")


def test_matching_shows_curves_and_a_second_client_sees_edits(browser, studio):
    server, st = studio
    page = connect(browser, server.get_port(), server, st)
    other = connect(browser, server.get_port(), server, st)
    page.get_by_role("button", name="Run matcher").click()
    assert wait_until(lambda: st.result is not None, timeout=240)
    js = ("() => window.__viserSceneTree.getState()['/strip/timeline'].message.props"
          ".render_height")
    assert wait_until(lambda: page.evaluate(js) > 0)
    assert np.isfinite(st.curves).any() and st.curve_names == ["start", "mid"]
    # the run says what it recomputed
    done = page.locator(".mantine-Notification-root", has_text="Matching done")
    done.wait_for(timeout=20_000)
    assert "matched 2 of 2 key frames anew" in done.inner_text()
    st.go(40)
    page.wait_for_timeout(500)
    shot(page, "tracked-frame")
    # a correction of a tracked frame is kept as the user's
    st.gui.joint.value = "r_wrist"
    st.click_pixel((30.0, 200.0))
    assert st.session.corrections()[40][6][:2] == [30.0, 200.0]
    assert st.frame_joints(40)[1][6] == "user"
    # both browsers are connected to the one shared state
    assert len(server.get_clients()) == 2
    shot(other, "second-client")
    # joints drawn by provenance and confidence: the corrected one blue, matched ones from
    # yellow (confident) to red (doubtful)
    from kfstudio.studio import overlays

    assert wait_until(lambda: st._joint_colours[6] == overlays.joint_style("user"))
    conf = st.frame_confidence(40)
    assert st._joint_colours[4] == overlays.joint_style("matched", conf[4])
    # the timeline plots the distance curves: the stroke's score that detection read
    assert len(st.stroke["stroke_score"]) == len(st.reader) and st.view.timeline.plot_h > 0
    # the correspondence field: only the selected joint's support points, coloured
    st.gui.joint.value = "r_elbow"
    page.get_by_label("Correspondence field").click()
    key = st.library.keyframes[int(st.result.chosen[40, 0])]
    js = ("() => window.__viserSceneTree.getState()['/overlay/field'].message.props"
          ".points.byteLength")
    assert wait_until(lambda: page.evaluate(js) > 0)
    n_field = len(st.n_field.points)  # each arrow: its line and a head of two strokes
    assert n_field % 3 == 0 and 0 < n_field // 3 <= len(key.support[4])
    shot(page, "field")


def test_reload_restores_the_autosaved_state(browser, clip, tmp_path):
    server, st = start_studio(clip, tmp_path / "p")
    st.session.edit("set_joint", name="start", joint=1, x=111.0, y=77.0)
    st.close()
    server.stop()
    server, st = start_studio(clip, tmp_path / "p")
    try:
        assert st.session.spec("start")["joints"][1] == [111.0, 77.0, 1.0]
        page = connect(browser, server.get_port(), server, st)
        st.go(20)
        assert wait_until(lambda: np.allclose(st.joint_nodes[1].position,
                                              st.view.to_world((111.0, 77.0), -0.02)))
        shot(page, "reopened")
    finally:
        st.close()
        server.stop()


def test_library_download_and_upload(browser, studio, clip):
    from kfstudio.io.library import read_library

    server, st = studio
    page = connect(browser, server.get_port(), server, st)
    page.get_by_role("tab", name="Files").click()
    with page.expect_download() as dl:
        page.get_by_role("button", name="Download library (.kfl)").click()
    lib = read_library(dl.value.path())
    assert list(lib.names()) == ["start", "mid"]
    n = len(st.session.keyframe_specs())
    page.locator("input[type=file]").set_input_files(files=[{
        "name": "lib.kfl", "mimeType": "application/zip",
        "buffer": (clip / "lib.kfl").read_bytes()}])
    assert wait_until(lambda: len(st.session.keyframe_specs()) == n + 2)
    names = [k["name"] for k in st.session.keyframe_specs()]
    assert "start_2" in names and "mid_2" in names
    shot(page, "files")


def test_a_rejected_upload_says_why_once_and_keeps_nothing(browser, studio):
    server, st = studio
    page = connect(browser, server.get_port(), server, st)
    page.get_by_role("tab", name="Files").click()
    n = len(st.session.keyframe_specs())
    before = sorted(p.name for p in (st.session.project / "imported").iterdir())
    page.locator("input[type=file]").set_input_files(files=[{
        "name": "broken.kfl", "mimeType": "application/zip", "buffer": b"PK\x03\x04 broken"}])
    note = page.locator(".mantine-Notification-root", has_text="Library rejected")
    note.wait_for(timeout=20_000)
    assert "broken.kfl" in note.inner_text() and note.count() == 1
    # viser's own "File uploaded successfully." never shows beside it
    page.wait_for_timeout(500)
    assert not page.get_by_text("File uploaded successfully.").is_visible()
    assert len(st.session.keyframe_specs()) == n
    assert sorted(p.name for p in (st.session.project / "imported").iterdir()) == before
    shot(page, "upload-rejected")


def test_an_error_in_a_button_reaches_the_browser(browser, studio):
    server, st = studio
    page = connect(browser, server.get_port(), server, st)
    st.go(20)  # the key frame "start": its silhouette has no vertices yet
    page.get_by_role("tab", name="Key frames").click()
    page.get_by_role("button", name="Close silhouette").click()
    note = page.locator(".mantine-Notification-root", has_text="at least 3 vertices")
    note.wait_for(timeout=20_000)
    assert note.count() == 1


def test_timeline_click_jumps_and_shortcuts_survive_widget_clicks(browser, studio):
    server, st = studio
    page = connect(browser, server.get_port(), server, st)
    v = st.view
    # the panel sits beside the canvas, not over the frame
    canvas = page.evaluate("() => { const r = window.__viserMutable.canvas"
                           ".getBoundingClientRect(); return [r.left, r.width]; }")
    assert canvas[0] + canvas[1] <= 1280 - 250, canvas
    # a click on the timeline goes to the frame under it, and the marker follows
    x, y = world_on_screen(page, server, (float(v.frame_x(50)),
                                          v.strip_top + v.strip_height / 2, 0.0))
    page.mouse.click(x, y)
    assert wait_until(lambda: st.frame == 50), st.frame
    assert wait_until(lambda: np.allclose(st.n_marker.points[0, 0, 0], v.frame_x(50),
                                          atol=1e-5))
    # shortcuts keep working after a checkbox or a button was clicked
    assert not st.gui.show_edges.value  # off by default: they covered the player
    page.get_by_label("Edge points").click()
    assert wait_until(lambda: st.gui.show_edges.value)
    # the checkbox gave the focus back to the page: the shortcuts are live again
    focus = "() => document.activeElement.tagName"
    assert wait_until(lambda: page.evaluate(focus) == "BODY"), page.evaluate(focus)
    page.keyboard.press("l")
    if not wait_until(lambda: st.frame > 50, 5):
        # a key event can be lost in a headless browser on a loaded machine (seen with
        # several earlier pages still open); a second press must then work
        page.keyboard.press("l")
    assert wait_until(lambda: st.frame > 50), (st.frame, page.evaluate(focus))
    f = st.frame
    page.get_by_role("button", name="+10").click()
    assert wait_until(lambda: st.frame == f + 10), st.frame
    assert wait_until(lambda: page.evaluate(focus) == "BODY"), page.evaluate(focus)
    page.keyboard.press("j")
    if not wait_until(lambda: st.frame < f + 10, 5):
        page.keyboard.press("j")
    assert wait_until(lambda: st.frame < f + 10), st.frame
    # arrow up zooms the timeline in about the current frame, 0 shows the whole video
    page.keyboard.press("ArrowUp")
    if not wait_until(lambda: st.window is not None, 5):
        page.keyboard.press("ArrowUp")
    assert wait_until(lambda: st.window is not None), st.window
    assert st.window[0] <= st.frame < st.window[1]
    page.keyboard.press("0")
    if not wait_until(lambda: st.window is None, 5):
        page.keyboard.press("0")
    assert wait_until(lambda: st.window is None)
    # the legend explains the overlays' colours
    legend = page.get_by_text("matched, doubtful")
    legend.wait_for(timeout=10_000)
    shot(page, "timeline")
    # choosing a joint in the drop-down gives the keys back: "l" steps a frame, it is not
    # typed into the field
    page.get_by_role("tab", name="Key frames").click()
    page.get_by_role("combobox", name="Joint", exact=True).click()
    page.get_by_role("option", name="r_knee", exact=True).click()
    assert wait_until(lambda: st.gui.joint.value == "r_knee")
    assert wait_until(lambda: page.evaluate(focus) == "BODY"), page.evaluate(focus)
    f = st.frame
    page.keyboard.press("l")
    if not wait_until(lambda: st.frame == f + 1, 5):
        page.keyboard.press("l")
    assert wait_until(lambda: st.frame >= f + 1), st.frame
    assert st.gui.joint.value == "r_knee"



def test_s_swaps_left_and_right_at_the_frame(browser, studio):
    """The S key, in the browser: the key frame at the current frame gets its left and right
    joints swapped, and ctrl+Z takes it back."""
    server, st = studio
    page = connect(browser, server.get_port(), server, st)
    spec = st.session.keyframe_specs()[0]
    st.go(spec["frame"])
    before = [list(v) for v in st.session.spec(spec["name"])["joints"]]
    mirror = list(st.session.skeleton.mirror)
    swapped = [before[m] for m in mirror]
    assert swapped != before

    def now():
        return [list(v) for v in st.session.spec(spec["name"])["joints"]]

    # a key event can be lost in a loaded headless browser; pressed again only where the
    # first reached nothing (a second swap would take the first back)
    for key, want in (("s", swapped), ("Control+z", before)):
        seq = st.session.seq
        page.keyboard.press(key)
        if not wait_until(lambda s=seq: st.session.seq != s, 10):
            page.keyboard.press(key)
        assert wait_until(lambda w=want: now() == w), (key, now())


def test_a_key_frame_made_from_a_tracked_frame_shows_rings_until_confirmed(browser, studio):
    """In the browser: "Make key frame from this frame" on a tracked frame copies the track's
    joints as unconfirmed (the readout says so, the markers are rings), "Confirm joints"
    takes them."""
    from kfstudio.model import PROVENANCE, Track
    from kfstudio.studio import overlays

    server, st = studio
    n, sk = len(st.reader), st.session.skeleton
    joints = np.zeros((n, len(sk.joints), 4), np.float32)
    joints[:, :, 0], joints[:, :, 1] = np.arange(len(sk.joints)) * 15 + 60, 120
    joints[:, :, 2:] = 1
    with st.lock:  # a track as a run leaves it (its joints matched)
        st.result = Track(sk, 25.0, st.session.video, (), (), np.zeros((n, 0), np.int32),
                          np.zeros((n, 0), np.float32), joints,
                          np.full((n, len(sk.joints)), PROVENANCE.index("matched"), np.uint8))
    page = connect(browser, server.get_port(), server, st)
    st.go(45)
    page.get_by_role("tab", name="Key frames").click()
    page.get_by_role("button", name="Make key frame from this frame").click()
    assert wait_until(lambda: st.session.keyframe_at(45) is not None)
    spec = st.session.keyframe_at(45)
    assert spec["unconfirmed"] == list(range(len(sk.joints)))
    page.get_by_role("tab", name="Sequence").click()  # the readout is there
    page.get_by_text("joints copied from the track, not confirmed").wait_for(timeout=10_000)
    ring = overlays.joint_style("unconfirmed")
    assert wait_until(lambda: st._joint_colours[0] == ring)
    page.get_by_role("tab", name="Key frames").click()
    page.get_by_role("button", name="Confirm joints").click()
    assert wait_until(lambda: "unconfirmed" not in st.session.keyframe_at(45))
    assert wait_until(lambda: st._joint_colours[0] == overlays.joint_style("keyframe"))
    shot(page, "keyframe-confirmed")
