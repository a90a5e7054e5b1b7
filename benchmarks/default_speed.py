"""Cost of the default path per frame, stage by stage, against Lucas-Kanade in the same run.

    .venv/bin/python benchmarks/default_speed.py [--workers 2] [--frames N]

Runs kfstudio's default (region, head/body quadrangles, matching, chain pass with colour,
temporal fusion) on the shipped sample with a cold cache, timing each stage by its progress
reports, then pyramidal Lucas-Kanade from frame 0 on the same frames (the cheapest
baseline a user would pick) and prints ms per frame and the ratio to it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from stage_clock import StageClock

from kfstudio.analysis import analyse, track
from kfstudio.evaluation.cases import trimmed
from kfstudio.io import open_video, read_truth
from kfstudio.io.library import read_library
from kfstudio.track.baselines import lucas_kanade
from kfstudio.track.pipeline import PipelineOptions
from kfstudio.track.temporal import FusionConfig

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    library = read_library(SAMPLE / "library.kfl")
    with tempfile.TemporaryDirectory() as tmp:
        video, _ = trimmed(SAMPLE, Path(tmp) / "clip", args.frames)
        n = read_truth(Path(tmp) / "clip" / "truth.json").n_frames
        clock = StageClock()
        t0 = time.perf_counter()
        a = analyse(video, library, PipelineOptions(), workers=args.workers,
                    cache_dir=Path(tmp) / "cache", progress=clock)
        clock.mark = time.perf_counter()
        t = track(a, library, workers=args.workers, progress=clock)
        total = time.perf_counter() - t0
        # the fusion again with and without the anchored motion tracks (two more LK passes
        # over the video), its own progress timing it
        fuse_ms = {}
        for label, cfg in (("with anchored tracks", FusionConfig()),
                           ("without", FusionConfig(track_coefficients=None))):
            again = StageClock()
            track(replace(a, cache_dir=None), library, workers=args.workers, fusion=cfg,
                  progress=again)
            fuse_ms[label] = 1000 * (again.end["fuse"] - again.start["fuse"]) / n
        t0 = time.perf_counter()
        with open_video(video) as v:
            lucas_kanade(iter(v), np.column_stack([t.joints[0, :, :2], np.ones((14, 2))]))
        lk = time.perf_counter() - t0
    print(f"{n} frames of the sample, {args.workers} workers, cold cache")
    for stage in clock.start:
        ms = 1000 * (clock.end[stage] - clock.start[stage]) / n
        print(f"  {stage:8s} {ms:7.1f} ms/frame")
    print(f"  {'total':8s} {1000 * total / n:7.1f} ms/frame (choosing key frames, writing "
          "and the gaps between stages included)")
    a, b = fuse_ms["with anchored tracks"], fuse_ms["without"]
    print(f"  fusion again: {a:.1f} ms/frame with the anchored tracks, {b:.1f} "
          f"without; ratio {a / b:.2f}")
    print(f"  Lucas-Kanade from frame 0: {1000 * lk / n:.1f} ms/frame; kfstudio default / LK = "
          f"{total / lk:.0f}x")


if __name__ == "__main__":
    main()
