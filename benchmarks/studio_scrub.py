"""Server-side cost of scrubbing the studio to a cached frame (target <= 50 ms at 640x360).

    .venv/bin/python benchmarks/studio_scrub.py

Renders a 640x360 clip, runs the matcher once, then times ``Studio.redraw`` (decode the
frame, JPEG-encode it, update joints, skeleton, region, quadrangles, edge points and the
curve marker) on random frames; the baseline is decoding the same frames alone.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from kfstudio.analysis import library_from_truth
from kfstudio.cli import main as cli_main
from kfstudio.io.library import write_library
from kfstudio.studio.serve import start


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        cli_main(["synth", "--out", str(out), "--seconds", "8", "--seed", "4", "--size",
                  "640x360"])
        lib = library_from_truth(out / "video.mp4", out / "truth.json", out / "masks.npz",
                                 [("a", 30, "upper"), ("b", 60, "upper")])
        write_library(out / "lib.kfl", lib)
        server, st = start([str(out / "video.mp4")], library=str(out / "lib.kfl"),
                           project=out / "proj", port=0, workers=2, level="full")
        try:
            st.run_matcher().join()
            rng = np.random.default_rng(0)
            frames = rng.integers(0, len(st.reader), 60)
            t0 = time.perf_counter()
            for f in frames:
                st.reader[int(f)]
            decode = (time.perf_counter() - t0) / len(frames)
            times = []
            for f in frames:
                st.frame = int(f)
                times.append(st.redraw())
            times = np.array(times) * 1000
            print(f"redraw of a cached frame at 640x360: median {np.median(times):.1f} ms, "
                  f"p90 {np.percentile(times, 90):.1f} ms (target 50 ms); decoding alone "
                  f"{1000 * decode:.1f} ms; ratio {np.median(times) / (1000 * decode):.1f}x")
        finally:
            st.close()
            server.stop()


if __name__ == "__main__":
    main()
