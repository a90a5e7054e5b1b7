"""Several clients scrubbing and editing one studio at once, through the real server.

    .venv/bin/python benchmarks/studio_clients.py [--clients 8] [--seconds 60]

Each client is a raw websocket (no browser) that, as fast as the server takes it, moves the
frame slider and drags a joint of a key frame (start, updates, end). Meanwhile a probe asks
for the page (GET /) every 0.25 s and times the answer: the event loop must stay free
(target: no request slower than 0.5 s). At the end the studio is stopped as Ctrl+C does
(target: saved and stopped in under 2 s), and every drag a client ended is counted in the
journal: applied, or refused (its key frame deleted) with a notification.
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from urllib.parse import urlsplit

import msgspec
import viser
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "forehand"
CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0], "position": [0, 0, -20],
          "fov": 0.3, "near": 0.01, "far": 1000.0, "image_height": 720, "image_width": 1280,
          "look_at": [0, 0, 0], "up_direction": [0, -1, 0]}


def drag(phase: str, j: int, x: float) -> dict:
    to = [x, 0.1, 0.0]
    return {"type": "SceneNodeDragMessage", "phase": phase, "name": f"/joints/j{j}",
            "instance_index": None, "start_position": to, "start_screen_pos": [0.5, 0.5],
            "end_position": to, "end_screen_pos": [0.5, 0.5], "button": "left",
            "modifier": None}


def client(st, url: str, stop: threading.Event, seed: int, sent: list) -> None:
    rng = random.Random(seed)
    ws = connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
    ws.send(msgspec.msgpack.encode(CAMERA))
    frame_uuid = st.gui.frame._impl.uuid
    n = len(st.reader)

    def drain() -> None:
        try:
            while True:
                ws.recv(timeout=0)
        except (TimeoutError, Exception):
            pass

    try:
        while not stop.is_set():
            for _ in range(5):  # a scrub
                ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": frame_uuid,
                                                "updates": {"value": rng.randrange(n)}}))
            ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": frame_uuid,
                                            "updates": {"value": 20}}))  # the key frame
            time.sleep(0.05)
            j = rng.randrange(8)
            ws.send(msgspec.msgpack.encode(drag("start", j, 0.0)))
            for k in range(3):
                ws.send(msgspec.msgpack.encode(drag("update", j, 0.01 * k)))
            ws.send(msgspec.msgpack.encode(drag("end", j, 0.02)))
            sent.append(1)
            drain()
            time.sleep(rng.uniform(0.02, 0.1))
    finally:
        ws.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args()
    from kfstudio.studio.serve import start, stop

    with tempfile.TemporaryDirectory() as tmp:
        server, st = start([str(SAMPLE / "video.mp4")], library=str(SAMPLE / "library.kfl"),
                           project=Path(tmp) / "p", port=0, workers=1)
        st.session.edit("add_keyframe", frame=20, name="bench", half="upper",
                        joints=[[100.0 + i, 100.0, 1.0] for i in range(14)])
        ended = {"applied": 0, "refused": 0}
        commit = st.session.end_drag

        def counted(*a, **k):
            try:
                commit(*a, **k)
            except ValueError:
                ended["refused"] += 1
                raise
            ended["applied"] += 1

        st.session.end_drag = counted
        parts = urlsplit(st.url)
        ws_url = f"ws://127.0.0.1:{parts.port}/?{parts.query}"
        stop_clients = threading.Event()
        sent: list = []
        threads = [threading.Thread(target=client, args=(st, ws_url, stop_clients, i, sent),
                                    daemon=True) for i in range(args.clients)]
        for t in threads:
            t.start()
        latencies = []
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            t0 = time.perf_counter()
            with urllib.request.urlopen(st.url, timeout=30) as answer:
                answer.read()
            latencies.append(time.perf_counter() - t0)
            time.sleep(0.25)
        stop_clients.set()
        for t in threads:
            t.join(timeout=5)
        lat = sorted(latencies)
        t0 = time.perf_counter()
        stop(server, st, leave=False)  # as Ctrl+C does
        took = time.perf_counter() - t0
        print(f"{args.clients} clients for {args.seconds:.0f} s: {len(sent)} drags ended; the "
              f"studio committed {ended['applied']} and refused {ended['refused']} with a "
              f"notification (the rest were still in flight when it stopped)")
        print(f"GET / while they ran: {len(lat)} requests, median {1000 * lat[len(lat) // 2]:.0f}"
              f" ms, slowest {1000 * lat[-1]:.0f} ms (target under 500 ms)")
        print(f"stopped and saved in {took:.2f} s (target under 2 s)", flush=True)
        return 0 if lat[-1] < 0.5 and took < 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
