"""The studio's re-run after an edit against the CLI's for the same edit, from the same cache.

    .venv/bin/python benchmarks/studio_rerun.py [--workers 2]   # ~4 min on 2 cores

The sample in a studio (in this process, no browser; its cache in a temporary folder):
"Run matcher" once, cold. Then for each edit, the cache as it is is copied aside, the edit
is made in the studio's session and "Run matcher" is timed until its track is shown; then
``kfstudio track`` (a fresh process, as a user runs it) with the studio's library after
the edit (exported, its halves' settings pinned as the studio's) is timed on the copy.
Edits: one upper-body key frame added (frame 120, the reference's joints), one of its
joints moved by 8 px, and nothing (a second run). Prints each pair, the studio's time as
a share of its cold run (targets of the speed issue: <= 1/6 for the added key frame,
<= 1/20 for one joint) and the ratio studio / CLI (target <= 1.2).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
ADDED = 120  # the frame made a key frame


def cli_run(video: Path, library: Path, cache: Path, workers: int, out: Path) -> float:
    env = {**os.environ, "KFSTUDIO_CACHE": str(cache.parent)}
    t0 = time.perf_counter()
    script = Path(sys.executable).parent / "kfstudio"  # the console script, as installed
    subprocess.run([str(script), "track", str(video), "--library",
                    str(library), "--out", str(out), "--cache", str(cache), "--workers",
                    str(workers)], check=True, env=env, capture_output=True, text=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        os.environ["KFSTUDIO_CACHE"] = str(tmp / "studio-cache")  # before the studio starts
        from kfstudio.io import read_truth
        from kfstudio.io.cache import results_cache_dir
        from kfstudio.io.library import write_library
        from kfstudio.studio.serve import start

        truth = read_truth(SAMPLE / "truth.json")
        video = SAMPLE / "video.mp4"
        server, st = start([str(video)], library=str(SAMPLE / "library.kfl"),
                           project=tmp / "project", port=0, workers=args.workers)
        try:
            t0 = time.perf_counter()
            st.run_matcher().join()
            cold = time.perf_counter() - t0
            print(f"studio, cold: {cold:.1f} s")
            joints = [[float(x), float(y), float(v > 0)] for x, y, v in truth.joints[ADDED]]
            edits = [
                ("one key frame added", "add_keyframe",
                 {"frame": ADDED, "name": "added", "half": "upper", "joints": joints}),
                ("one of its joints moved 8 px", "set_joint",
                 {"name": "added", "joint": 6, "x": joints[6][0] + 8, "y": joints[6][1]}),
                ("nothing (a second run)", None, {}),
            ]
            ratios = []
            for what, op, kwargs in edits:
                before = tmp / f"cache-{len(ratios)}"
                shutil.copytree(results_cache_dir(), before)
                if op:
                    st.session.edit(op, **kwargs)
                t0 = time.perf_counter()
                st.run_matcher().join()
                studio = time.perf_counter() - t0
                lib_path = tmp / f"library-{len(ratios)}.kfl"
                write_library(lib_path, st.session.pin_settings(st.library))
                cli = cli_run(video, lib_path, before, args.workers,
                              tmp / f"track-{len(ratios)}.kft")
                ratios.append(studio / cli)
                print(f"{what}: studio {studio:.1f} s ({studio / cold:.3f} of cold), CLI "
                      f"{cli:.1f} s, ratio {studio / cli:.2f}", flush=True)
            print(f"ratio studio / CLI: {', '.join(f'{r:.2f}' for r in ratios)} "
                  f"(largest {max(ratios):.2f})")
        finally:
            st.close()
            server.stop()


if __name__ == "__main__":
    main()
