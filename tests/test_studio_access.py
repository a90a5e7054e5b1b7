"""No web page may drive the studio: through the real server with a raw websocket client (no
browser), a foreign Origin, a foreign Host, a missing or wrong token and a value never offered
are each refused; the studio's own page with its token gets through."""

from __future__ import annotations

import socket
import time
import urllib.error
import urllib.request
from pathlib import Path
from urllib.parse import urlsplit

import pytest

viser = pytest.importorskip("viser")
msgspec = pytest.importorskip("msgspec")
from websockets.exceptions import InvalidStatus  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

from kfstudio.studio.access import Access, offered  # noqa: E402

VIDEO = Path(__file__).resolve().parents[1] / "sample_data" / "forehand" / "video.mp4"
CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0], "position": [0, 0, -20],
          "fov": 0.3, "near": 0.01, "far": 1000.0, "image_height": 720, "image_width": 1280,
          "look_at": [0, 0, 0], "up_direction": [0, -1, 0]}


@pytest.fixture(scope="module")
def two_videos(tmp_path_factory):
    from kfstudio.io import open_video, write_video

    out = tmp_path_factory.mktemp("access")
    paths = []
    for name, start in (("a.mp4", 0), ("b.mp4", 30)):
        with open_video(VIDEO) as v:
            write_video(out / name, (v[i] for i in range(start, start + 20)), v.fps, v.size)
        paths.append(out / name)
    private = out / "private"
    private.mkdir()
    with open_video(VIDEO) as v:
        write_video(private / "secret.mp4", (v[i] for i in range(10)), v.fps, v.size)
    return out, paths, private / "secret.mp4"


@pytest.fixture()
def studio(two_videos, tmp_path):
    from kfstudio.studio.serve import start

    _, paths, _ = two_videos
    server, st = start([str(p) for p in paths], project=tmp_path / "p", port=0, workers=1)
    yield server, st
    st.close()
    server.stop()


def ws_url(st, *, token=True) -> str:
    parts = urlsplit(st.url)
    query = f"?{parts.query}" if token else ""
    return f"ws://127.0.0.1:{parts.port}/{query}"


def open_ws(url, *, as_host=None, **headers):
    """A raw client; ``as_host`` names another host in the URL (so in the Host header) while
    the socket still goes to this machine, as a DNS-rebinding page's would."""
    sock = None
    if as_host is not None:
        parts = urlsplit(url)
        sock = socket.create_connection(("127.0.0.1", parts.port), timeout=10)
        url = url.replace("127.0.0.1", as_host, 1)
    return connect(url, sock=sock, subprotocols=[f"viser-v{viser.__version__}"],
                   max_size=None, additional_headers=headers or None, open_timeout=10)


def refused(url, as_host=None, **headers) -> int:
    with pytest.raises(InvalidStatus) as err:
        open_ws(url, as_host=as_host, **headers).close()
    return err.value.response.status_code


def test_the_printed_url_carries_a_fresh_token_per_run(studio):
    _, st = studio
    token = urlsplit(st.url).query.removeprefix("token=")
    assert len(token) >= 24 and Access.new().token != Access.new().token


def test_a_foreign_origin_is_refused(studio):
    _, st = studio
    for origin in ("http://evil.example.com", "null", "file://",
                   f"http://evil.example.com:{urlsplit(st.url).port}", "http://127.0.0.1:1"):
        assert refused(ws_url(st), Origin=origin) == 403, origin


def test_a_foreign_host_is_refused_dns_rebinding(studio):
    _, st = studio
    port = urlsplit(st.url).port
    assert refused(ws_url(st), as_host="evil.example.com") == 403
    assert refused(ws_url(st), as_host="evil.example.com",
                   Origin=f"http://evil.example.com:{port}") == 403
    assert refused(ws_url(st), Host=f"127.0.0.1:{port}") == 403  # two Host headers
    ws = open_ws(ws_url(st), as_host="localhost")
    ws.close()


def test_a_missing_or_wrong_token_is_refused(studio):
    _, st = studio
    assert refused(ws_url(st, token=False)) == 403
    assert refused(ws_url(st, token=False) + "?token=wrong") == 403
    page = st.url.split("?")[0]
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(page, timeout=10)
    assert err.value.code == 403 and b"token" in err.value.read()


def test_the_studios_own_page_gets_a_cookie_its_websocket_then_sends(studio):
    _, st = studio
    port = urlsplit(st.url).port
    with urllib.request.urlopen(st.url, timeout=10) as answer:
        assert answer.status == 200
        cookie = answer.headers["Set-Cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    pair = cookie.split(";")[0]
    own = f"http://127.0.0.1:{port}"
    for host in (own, f"http://localhost:{port}"):
        ws = open_ws(ws_url(st, token=False), Origin=host, Cookie=pair)
        ws.close()
    ws = open_ws(ws_url(st))  # a raw client with the token in its URL and no Origin
    ws.close()


def send_and_settle(ws, *messages, wait=1.0):
    for m in messages:
        ws.send(msgspec.msgpack.encode(m))
    end = time.monotonic() + wait
    while time.monotonic() < end:
        try:
            ws.recv(timeout=0.1)
        except TimeoutError:
            pass


def test_a_video_never_offered_is_not_opened(studio, two_videos):
    _server, st = studio
    _, paths, secret = two_videos
    ws = open_ws(ws_url(st))
    try:
        uuid = st.gui.video._impl.uuid
        send_and_settle(ws, CAMERA, {"type": "GuiUpdateMessage", "uuid": uuid,
                                     "updates": {"value": str(secret)}})
        assert st.session.video == str(paths[0]) and st.gui.video.value == str(paths[0])
        # nor can a client widen the options it is offered, or set a property but the value
        send_and_settle(ws, {"type": "GuiUpdateMessage", "uuid": uuid,
                             "updates": {"options": [str(secret)], "value": str(secret)}})
        assert st.session.video == str(paths[0])
        assert str(secret) not in st.gui.video.options
        # what was offered still works
        send_and_settle(ws, {"type": "GuiUpdateMessage", "uuid": uuid,
                             "updates": {"value": str(paths[1])}}, wait=3.0)
        assert st.session.video == str(paths[1])
    finally:
        ws.close()
    with pytest.raises(ValueError, match="not one of the videos"):
        st.open_video(str(secret))


def test_a_step_never_offered_or_a_disabled_button_does_nothing(studio):
    _, st = studio
    ws = open_ws(ws_url(st))
    try:
        send_and_settle(ws, CAMERA, wait=0.3)
        go_to(ws, st, 5)
        step = next(h for h in st.server.gui._gui_input_handle_from_uuid.values()
                    if getattr(h._impl.props, "options", None) == ("-10", "-1", "+1", "+10"))
        send_and_settle(ws, {"type": "GuiUpdateMessage", "uuid": step._impl.uuid,
                             "updates": {"value": "+1000"}})
        assert st.frame == 5
        send_and_settle(ws, {"type": "GuiUpdateMessage", "uuid": step._impl.uuid,
                             "updates": {"value": "+10"}})
        assert wait_for(lambda: st.frame == 15)
    finally:
        ws.close()


def test_a_frame_outside_the_slider_is_dropped(studio):
    _, st = studio
    ws = open_ws(ws_url(st))
    try:
        send_and_settle(ws, CAMERA, {"type": "GuiUpdateMessage", "uuid": st.gui.frame._impl.uuid,
                                     "updates": {"value": 10**9}})
        assert st.gui.frame.value == 0
        send_and_settle(ws, {"type": "GuiUpdateMessage", "uuid": st.gui.frame._impl.uuid,
                             "updates": {"value": 5}})
        assert st.gui.frame.value == 5
    finally:
        ws.close()


class _Props:
    def __init__(self, **kw):
        self.__dict__.update(kw)


class _State:
    def __init__(self, value, is_button=False, **props):
        self.value, self.is_button, self.props = value, is_button, _Props(**props)


@pytest.mark.parametrize(("state", "value", "ok"), [
    (_State("a", options=("a", "b")), "b", True),
    (_State("a", options=("a", "b")), "c", False),
    (_State("a", options=("a", "b")), 3, False),
    (_State("a", options=("a", "b"), disabled=True), "b", False),
    (_State(1.0, min=0, max=10), 10, True),
    (_State(1.0, min=0, max=10), 11, False),
    (_State(1.0, min=0, max=10), float("nan"), False),
    (_State(1.0, min=0, max=10), "5", False),
    (_State(1.0, min=None, max=None), True, False),
    (_State(False), True, True),
    (_State(False), 1, False),
    (_State("name"), "x" * 10_001, False),
    (_State("name"), "x", True),
    (_State(False, is_button=True), True, True),
    (_State(False, is_button=True, disabled=True), True, False),
    (_State("-10", is_button=True, options=("-10", "+10")), "+10", True),
    (_State("-10", is_button=True, options=("-10", "+10")), "+1000", False),
    (_State((1.0, 2.0), min=(0, 0), max=(5, 5)), [1, 6], False),
    (_State((1.0, 2.0), min=(0, 0), max=(5, 5)), [1, 4], True),
    (_State((1.0, 2.0), min=None, max=None), [1], False),
])
def test_offered_accepts_only_what_the_input_offers(state, value, ok):
    assert offered(state, value) is ok


@pytest.mark.parametrize(("host", "headers", "reason"), [
    ("127.0.0.1", {"Host": "127.0.0.1:9"}, None),
    ("127.0.0.1", {"Host": "[::1]:9"}, None),
    ("127.0.0.1", {"Host": "studio.lan:9"}, "host"),
    ("studio.lan", {"Host": "studio.lan:9", "Origin": "http://studio.lan:9"}, None),
    ("0.0.0.0", {"Host": "10.1.2.3:9", "Origin": "http://10.1.2.3:9"}, None),
    ("0.0.0.0", {"Host": "10.1.2.3:9", "Origin": "http://evil.example.com:9"}, "origin"),
    ("127.0.0.1", {}, "Host"),
    ("127.0.0.1", {"Host": "127.0.0.1:9", "Origin": "https://127.0.0.1:9"}, None),
    ("127.0.0.1", {"Host": "127.0.0.1:9", "Origin": "http://127.0.0.1:bad"}, "origin"),
])
def test_host_and_origin_rules_without_a_token(host, headers, reason):
    got = Access(None, host).refusal(headers, "/", 9)
    assert (got is None) if reason is None else (reason in got)


# -- a drag edits what was dragged: two raw clients through the real server ----------------------
def drag(phase, j, to=(0.1, 0.1, 0.0)):
    return {"type": "SceneNodeDragMessage", "phase": phase, "name": f"/joints/j{j}",
            "instance_index": None, "start_position": list(to), "start_screen_pos": [0.5, 0.5],
            "end_position": list(to), "end_screen_pos": [0.5, 0.5], "button": "left",
            "modifier": None}


def set_frame(st, t):
    return {"type": "GuiUpdateMessage", "uuid": st.gui.frame._impl.uuid, "updates": {"value": t}}


@pytest.fixture()
def two_clients(studio):
    server, st = studio
    st.session.edit("add_keyframe", frame=3, name="k", half="upper",
                    joints=[[10.0 + i, 20.0, 1.0] for i in range(14)])
    st.refresh_keyframe_list()
    a, b = open_ws(ws_url(st)), open_ws(ws_url(st))
    send_and_settle(a, CAMERA, wait=0.3)
    send_and_settle(b, CAMERA, wait=0.3)
    assert len(server.get_clients()) == 2
    yield st, a, b
    a.close()
    b.close()


def go_to(ws, st, t):
    send_and_settle(ws, set_frame(st, t), wait=0.3)
    assert wait_for(lambda: st.frame == t)


def wait_for(fn, timeout=10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if fn():
            return True
        time.sleep(0.05)
    return False


def journal_ops(st) -> list[str]:
    import json
    lines = (Path(st.session.project) / "journal.jsonl").read_text().splitlines()
    return [json.loads(line)["op"] for line in lines if line.strip()]


def test_a_drag_started_on_a_key_frame_stays_on_it_while_another_client_scrubs(two_clients):
    st, a, b = two_clients
    go_to(a, st, 3)
    send_and_settle(a, drag("start", 6), drag("update", 6), wait=0.5)
    go_to(b, st, 12)
    send_and_settle(a, drag("end", 6), wait=0.5)
    assert st.session.corrections() == {}  # not a correction at the frame B scrubbed to
    assert st.session.spec("k")["joints"][6][:2] != [16.0, 20.0]  # the key frame's wrist moved


def test_a_drag_whose_key_frame_is_deleted_meanwhile_is_refused(two_clients):
    st, a, _b = two_clients
    st.session.edit("add_keyframe", frame=8, name="other", half="upper",
                    joints=[[1.0, 1.0, 1.0]] * 14)
    before = journal_ops(st)
    go_to(a, st, 3)
    send_and_settle(a, drag("start", 6), wait=0.5)
    st.session.edit("remove_keyframe", name="k")  # as client B's button would
    send_and_settle(a, drag("end", 6), wait=0.5)
    assert journal_ops(st) == [*before, "remove_keyframe"]
    assert st.session.spec("other")["joints"][6] == [1.0, 1.0, 1.0]


def test_a_drag_lands_on_its_joint_by_name_when_another_is_removed_meanwhile(two_clients):
    st, a, _ = two_clients
    joints = st.session.skeleton.joints
    wrist = joints[6]
    go_to(a, st, 3)
    send_and_settle(a, drag("start", 6), wait=0.5)
    st.session.edit("remove_joint", name=joints[2])  # the indices after it shift by one
    before = dict(zip(st.session.skeleton.joints, st.session.spec("k")["joints"], strict=True))
    send_and_settle(a, drag("update", 6), drag("end", 6), wait=0.5)
    after = dict(zip(st.session.skeleton.joints, st.session.spec("k")["joints"], strict=True))
    assert after[wrist] != before[wrist]
    assert {n: v for n, v in after.items() if n != wrist} == {
        n: v for n, v in before.items() if n != wrist}


def test_a_drag_whose_joint_is_removed_meanwhile_is_refused(two_clients):
    st, a, _ = two_clients
    wrist = st.session.skeleton.joints[6]
    go_to(a, st, 3)
    send_and_settle(a, drag("start", 6), wait=0.5)
    st.session.edit("remove_joint", name=wrist)
    before = st.session.spec("k")["joints"]
    send_and_settle(a, drag("update", 6), drag("end", 6), wait=0.5)
    assert st.session.spec("k")["joints"] == before
    assert journal_ops(st)[-1] == "remove_joint"


def test_four_clients_dragging_keep_the_event_loop_free_and_every_drag_lands(two_clients):
    """Through the real server: while raw clients scrub and drag as fast as they can, the
    page is answered quickly (nothing heavy on the event loop) and each drag they end is
    committed (none lost, none applied twice)."""
    import threading

    st, a, b = two_clients
    ws = [a, b, open_ws(ws_url(st)), open_ws(ws_url(st))]
    for w in ws[2:]:
        send_and_settle(w, CAMERA, wait=0.2)
    go_to(a, st, 3)
    ended = {"n": 0}
    commit = st.session.end_drag

    def counted(*args, **kwargs):
        commit(*args, **kwargs)
        ended["n"] += 1

    st.session.end_drag = counted
    stop = threading.Event()
    sent = [0] * len(ws)

    def client(i):
        while not stop.is_set():
            ws[i].send(msgspec.msgpack.encode(drag("start", i)))
            for k in range(3):
                ws[i].send(msgspec.msgpack.encode(drag("update", i, (0.01 * k, 0.1, 0.0))))
            ws[i].send(msgspec.msgpack.encode(drag("end", i)))
            sent[i] += 1
            try:
                while True:
                    ws[i].recv(timeout=0)
            except Exception:
                pass
            time.sleep(0.01)

    threads = [threading.Thread(target=client, args=(i,), daemon=True) for i in range(4)]
    for t in threads:
        t.start()
    slowest = 0.0
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        t0 = time.perf_counter()
        urllib.request.urlopen(st.url, timeout=30).read()
        slowest = max(slowest, time.perf_counter() - t0)
        time.sleep(0.2)
    stop.set()
    for t in threads:
        t.join()
    assert wait_for(lambda: ended["n"] == sum(sent), timeout=20), (ended, sent)
    assert slowest < 0.5
    for w in ws[2:]:
        w.close()


def test_clicks_sent_just_before_the_studio_stops_are_all_applied(studio):
    """Through the real server: 300 clicks on the image from a raw client, then the studio
    stops at once (as Ctrl+C does): every click the server received is in the project."""
    import json

    from viser import _messages

    server, st = studio
    received = []
    server._websock_server.register_handler(_messages.ScenePointerMessage,
                                            lambda cid, m: received.append(m))
    ws = open_ws(ws_url(st))
    send_and_settle(ws, CAMERA, wait=0.3)
    go_to(ws, st, 4)  # not a key frame: each click is a correction of frame 4
    v = st.view
    for i in range(300):
        o = v.to_world((100.0 + i % 200, 120.0), -20.0)
        ws.send(msgspec.msgpack.encode({
            "type": "ScenePointerMessage", "event_type": "click", "ray_origin": o.tolist(),
            "ray_direction": [0.0, 0.0, 1.0], "screen_pos": [[0.5, 0.5]], "modifier": None}))
    # every click reaches the server before the stop (a click still in the socket when the
    # studio stops was never received, so nothing was promised for it); the edits they queue
    # are not waited for: the stop must apply them itself
    deadline = time.monotonic() + 60.0
    while len(received) < 300 and time.monotonic() < deadline:
        time.sleep(0.01)
    project = Path(st.session.project)
    st.close()
    ws.close()
    snap = json.loads((project / "project.json").read_text())
    assert len(received) == 300 and snap["seq"] == 300
