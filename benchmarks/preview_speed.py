"""The first pass against the full run: seconds and upper-body PCK@0.2 (PCK@0.1).

On the shipped sample (and the golf swings of ../shared/data with their own 4 key frames,
when present) ``kfstudio.preview.preview_track`` (every K-th frame tracked, the rest
filled) and the full default run with a cold cache, in the same process, and the ratio of
their times.

    .venv/bin/python benchmarks/preview_speed.py [--every K] [--golf]   # ~3 min, 2 cores
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from kfstudio.analysis import analyse, track
from kfstudio.io import read_truth
from kfstudio.io.library import read_library
from kfstudio.preview import preview_track
from kfstudio.track.metrics import pck

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def clips(golf: bool, work: Path):
    yield "sample", SAMPLE / "video.mp4", read_library(SAMPLE / "library.kfl"), \
        read_truth(SAMPLE / "truth.json")
    if golf:
        sys.path.insert(0, str(Path(__file__).parent))
        from fusion_fit import golf_cases

        for case in golf_cases(work):
            yield case.name, case.video, case.library, case.truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=None,
                    help="the step (default: track.config.preview_every, as track --preview)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--golf", action="store_true", help="also the golf swings (shared data)")
    ap.add_argument("--studio", action="store_true",
                    help="instead: the studio on the sample, from Run matcher to the first "
                         "pass shown and to the full run shown (an empty cache)")
    args = ap.parse_args()
    if args.studio:
        return studio(args.workers)
    with tempfile.TemporaryDirectory() as tmp:
        for name, video, lib, truth in clips(args.golf, Path(tmp)):
            def score(t, alpha, truth=truth, lib=lib):
                return pck(t.joints, truth.joints, truth.boxes, alpha, lib.skeleton.upper)

            t0 = time.perf_counter()
            first = preview_track(video, lib, args.every, workers=args.workers)
            t_first = time.perf_counter() - t0
            t0 = time.perf_counter()
            a = analyse(video, lib, workers=args.workers, cache_dir=Path(tmp) / name)
            full = track(a, lib, workers=args.workers)
            t_full = time.perf_counter() - t0
            every = first.meta["preview"]["every"]
            print(f"{name}: {truth.n_frames} frames; preview (every {every}th) "
                  f"{t_first:.1f} s, PCK@0.2 {score(first, 0.2):.3f} "
                  f"({score(first, 0.1):.3f}); full {t_full:.1f} s, {score(full, 0.2):.3f} "
                  f"({score(full, 0.1):.3f}); preview / full time = {t_first / t_full:.2f}",
                  flush=True)


def studio(workers: int) -> None:
    """The studio's "Run matcher" on the sample with an empty cache (its own, in a temporary
    folder), timed from the button to the first pass on screen and to the full run's."""
    import os

    with tempfile.TemporaryDirectory() as tmp:
        os.environ["KFSTUDIO_CACHE"] = str(Path(tmp) / "cache")
        from kfstudio.studio.serve import start, stop

        server, st = start([str(SAMPLE / "video.mp4")], library=str(SAMPLE / "library.kfl"),
                           project=Path(tmp) / "p", port=0, workers=workers)
        try:
            time.sleep(3.0)  # the worker processes start with the studio (warm_pool)
            t0 = time.perf_counter()
            job = st.run_matcher()
            while st.result is None and job.is_alive():
                time.sleep(0.02)
            t_first = time.perf_counter() - t0
            every = st.result.meta.get("preview", {}).get("every") if st.result else None
            job.join()
            t_full = time.perf_counter() - t0
        finally:
            stop(server, st, leave=False)
    print(f"studio, sample: Run matcher -> first pass shown (every {every}th frame) "
          f"{t_first:.1f} s (target 5 s); -> full run shown {t_full:.1f} s; first / full = "
          f"{t_first / t_full:.2f}", flush=True)


if __name__ == "__main__":
    main()
