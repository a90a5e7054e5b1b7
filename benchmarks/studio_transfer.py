"""The server's share of a frame change: redraw and websocket transfer, apart from the browser.

    .venv/bin/python benchmarks/studio_transfer.py [--changes 40] [--only sample|golf|1080p]

On the shipped sample (480x360, its library) and on a rendered 1920x1080 clip (two key
frames from its exact joints), each matched once so that every overlay is drawn, a raw
websocket client (what the browser's page is to the server) sets the frame slider to a
random frame and times, in its own clock, from sending that update to receiving the
message that carries the new frame's image: the server's handling, its redraw (decoding
the frame, encoding the image, every overlay) and the transfer of the bytes. Printed
beside it: the redraw alone (``Studio.redraw``), the image's encoding alone (the same
call viser makes), the bytes of the image sent, and decoding the frame alone. Each video
twice: once the studio has read its display frames ahead (``studio.prefetch``, which it
does after opening a video), and with nothing read ahead (the frames of a long video
beyond the read-ahead budget, or before the reader got there). With the shared data, a
real golf swing (360x640, a phone's video: 55 ms to decode a frame at random) as well.
Target (the speed issue): redraw + transfer <= 50 ms per frame change. What the browser
adds on top (its ~230 ms floor per scene update without a GPU) is measured by
benchmarks/studio_latency.py.
"""

from __future__ import annotations

import argparse
import itertools
import random
import tempfile
import time
from pathlib import Path
from urllib.parse import urlsplit

import cv2
import msgspec
import numpy as np
import viser
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "forehand"
CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0], "position": [0, 0, -20],
          "fov": 0.3, "near": 0.01, "far": 1000.0, "image_height": 1000,
          "image_width": 1600, "look_at": [0, 0, 0], "up_direction": [0, -1, 0]}


def _frame_images(raw: bytes) -> list[int]:
    """The byte sizes of every /frame image update in one of viser's windows (8 bytes
    msgpack length, 8 bytes compressed length, the zstd-compressed msgpack, then the raw
    binary buffers its placeholders index)."""
    import zstandard

    compressed = int.from_bytes(raw[8:16], "little")
    window = msgspec.msgpack.decode(zstandard.ZstdDecompressor().decompress(
        raw[16:16 + compressed], max_output_size=int.from_bytes(raw[:8], "little")))
    lengths = window.get("binaryBufferLengths", ())
    found = []

    def walk(m) -> None:
        if isinstance(m, dict):
            if m.get("name") == "/frame" and isinstance(m.get("updates"), dict) and \
                    "_data" in m["updates"]:
                data = m["updates"]["_data"]
                found.append(len(data) if isinstance(data, bytes) else
                             next((lengths[v] for v in data.values() if isinstance(v, int)),
                                  0) if isinstance(data, dict) else 0)
            for v in m.values():
                if isinstance(v, (dict, list)):
                    walk(v)
        elif isinstance(m, list):
            for v in m:
                walk(v)

    walk(window["messages"])
    return found


def measure(video: str, library: str, changes: int, work: Path, read_ahead: bool) -> dict:
    from viser._scene_api import _encode_image_binary

    from kfstudio.io.video import open_video
    from kfstudio.studio import prefetch
    from kfstudio.studio.drawing import SHARPEN_S
    from kfstudio.studio.serve import start, stop

    budget = prefetch.BUDGET
    prefetch.BUDGET = budget if read_ahead else 0  # 0: nothing read ahead, every frame decoded
    try:
        server, st = start([video], library=library, project=work / "p", port=0, workers=2,
                           level="transfer")
    finally:
        prefetch.BUDGET = budget
    try:
        st.run_matcher().join()
        t0 = time.perf_counter()
        if not st.prefetched.finished.wait(timeout=600):
            raise SystemExit("the display frames were not read ahead within 10 min")
        ahead = (len(st.prefetched), st.prefetched.bytes, time.perf_counter() - t0)
        parts = urlsplit(st.url)
        ws = connect(f"ws://127.0.0.1:{parts.port}/?{parts.query}",
                     subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                     origin=f"http://127.0.0.1:{parts.port}")
        ws.send(msgspec.msgpack.encode(CAMERA))
        time.sleep(2.0)
        try:
            while True:
                ws.recv(timeout=0.5)
        except TimeoutError:
            pass
        uuid = st.gui.frame._impl.uuid
        rng = random.Random(0)
        n = len(st.reader)
        out = {}
        for mode in ("random", "next"):
            change_ms, sizes = [], []
            for _ in range(changes):
                t = rng.randrange(n) if mode == "random" else (st.frame + 1) % n
                while t == st.frame:
                    t = rng.randrange(n)
                t0 = time.perf_counter()
                ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid,
                                                "updates": {"value": t}}))
                got = None
                while got is None and time.perf_counter() - t0 < 10:
                    images = _frame_images(ws.recv(timeout=10))
                    got = images[0] if images else None
                if got is None:
                    raise SystemExit("no frame image arrived within 10 s")
                change_ms.append(1000 * (time.perf_counter() - t0))
                sizes.append(got)
                # a user who stops on the frame gets it again at full size after
                # drawing.SHARPEN_S: wait that out so it is not taken for the next change's
                time.sleep(SHARPEN_S + 0.15)
                try:
                    while True:
                        ws.recv(timeout=0.05)
                except TimeoutError:
                    pass
            out[mode] = (float(np.median(change_ms)), float(np.percentile(change_ms, 90)))
        out["kb"] = float(np.median(sizes)) / 1024
        ws.close()
        redraw_ms, encode_ms = [], []
        for _ in range(20):
            st.frame = rng.randrange(n)
            redraw_ms.append(1000 * st.redraw())
            shown = st.display_image(st.reader[st.frame])
            t0 = time.perf_counter()
            _encode_image_binary(cv2.cvtColor(shown, cv2.COLOR_BGR2RGB), "jpeg",
                                 jpeg_quality=85)
            encode_ms.append(1000 * (time.perf_counter() - t0))
        h, w = st.reader[0].shape[:2]
        shown_h, shown_w = st.display_image(st.reader[0]).shape[:2]
    finally:
        stop(server, st, leave=False)
    decode = {}
    with open_video(video) as reader:  # a reader of its own: nothing cached
        for mode in ("random", "next"):
            ms, t = [], 0
            for _ in range(20):
                t = rng.randrange(n) if mode == "random" else (t + 1) % n
                t0 = time.perf_counter()
                reader[t]
                ms.append(1000 * (time.perf_counter() - t0))
            decode[mode] = float(np.median(ms))
    return {"size": f"{w}x{h}", "sent": f"{shown_w}x{shown_h}", **out, "ahead": ahead,
            "redraw": float(np.median(redraw_ms)), "encode": float(np.median(encode_ms)),
            "decode": decode}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--changes", type=int, default=40)
    parser.add_argument("--only", choices=("sample", "golf", "1080p"), default=None)
    args = parser.parse_args()
    from kfstudio.analysis import library_from_truth
    from kfstudio.cli import main as cli_main
    from kfstudio.io.library import write_library

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cases = []
        if args.only in (None, "sample"):
            cases.append(("sample", str(SAMPLE / "video.mp4"), str(SAMPLE / "library.kfl")))
        swing = ROOT.parent / "shared" / "data" / "golf_swings" / "swing3.mp4"
        if args.only in (None, "golf") and swing.exists():
            from cross_person import golf_library  # benchmarks/: the golfer's own phases

            write_library(work / "golf3.kfl", golf_library(3, work))
            cases.append(("golf swing 3", str(swing), str(work / "golf3.kfl")))
        if args.only in (None, "1080p"):
            clip = work / "clip"
            cli_main(["synth", "--out", str(clip), "--seconds", "4", "--seed", "4", "--size",
                      "1920x1080"])
            lib = library_from_truth(clip / "video.mp4", clip / "truth.json",
                                     clip / "masks.npz", [("a", 20, "upper"), ("b", 60, "upper")])
            write_library(work / "lib.kfl", lib)
            cases.append(("1080p render", str(clip / "video.mp4"), str(work / "lib.kfl")))
        for (name, video, library), read_ahead in itertools.product(cases, (True, False)):
            r = measure(video, library, args.changes,
                        work / f"{name.replace(' ', '_')}-{read_ahead}", read_ahead)
            kept, size, waited = r["ahead"]
            ahead = (f"{kept} frames read ahead, {size / 2**20:.1f} MB, done {waited:.1f} s "
                     "after the matcher" if read_ahead else "nothing read ahead")
            print(f"{name} ({r['size']}, image sent first {r['sent']}, {r['kb']:.0f} KB JPEG; "
                  f"{ahead})", flush=True)
            for mode, what in (("random", "a random frame"), ("next", "the next frame")):
                print(f"  slider to {what}, update sent -> image received: median "
                      f"{r[mode][0]:.1f} ms, p90 {r[mode][1]:.1f} ms (target 50 ms); decoding "
                      f"it alone {r['decode'][mode]:.1f} ms", flush=True)
            print(f"  redraw alone (random frames) {r['redraw']:.1f} ms, of which encoding the "
                  f"image {r['encode']:.1f} ms; random change / redraw = "
                  f"{r['random'][0] / r['redraw']:.2f}", flush=True)


if __name__ == "__main__":
    main()
