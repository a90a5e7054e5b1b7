"""Cost of the default path per frame, stage by stage, against Lucas-Kanade in the same run.

    .venv/bin/python benchmarks/default_speed.py [--workers 2] [--frames N]
    .venv/bin/python benchmarks/default_speed.py --settings options.rho=0.125

Runs kfstudio's default (region, head/body quadrangles, matching, chain pass with colour,
temporal fusion) on the shipped sample with a cold cache, timing each stage by its progress
reports, then pyramidal Lucas-Kanade from frame 0 on the same frames (the cheapest
baseline a user would pick) and prints ms per frame and the ratio to it; with --settings
also a cold run with settings of the method changed, stage by stage, as a ratio to the
default's (the same process, the same frames, both after a 10-frame run that starts the
worker processes).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from speed_curve import parse_setting
from stage_clock import StageClock

from kfstudio.analysis import analyse, track
from kfstudio.evaluation.cases import trimmed
from kfstudio.io import open_video, read_truth
from kfstudio.io.library import read_library
from kfstudio.track.baselines import lucas_kanade
from kfstudio.track.pipeline import PipelineOptions
from kfstudio.track.temporal import FusionConfig

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def timed_run(video: Path, library, workers: int, cache: Path, made: dict | None = None):
    """(stage clock, seconds, analysis, track) of one cold default run; ``made``:
    ``speed_curve.parse_setting``'s ``config``, ``region`` and ``options`` instead."""
    made = made or {}
    clock = StageClock()
    t0 = time.perf_counter()
    a = analyse(video, library, made.get("options") or PipelineOptions(), workers=workers,
                cache_dir=cache, progress=clock, config=made.get("config"),
                region=made.get("region"))
    clock.mark = time.perf_counter()
    t = track(a, library, workers=workers, progress=clock, config=made.get("config"),
              fusion=made.get("fusion"))
    return clock, time.perf_counter() - t0, a, t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--settings", default=None, metavar="NAME=VALUE[,...]",
                        help="also a cold run with settings of the method changed "
                             "(speed_curve.py's names, e.g. options.rho=0.125), and its "
                             "ratio to the default's")
    args = parser.parse_args()
    setting = parse_setting(args.settings) if args.settings else None
    library = read_library(SAMPLE / "library.kfl")
    with tempfile.TemporaryDirectory() as tmp:
        video, _ = trimmed(SAMPLE, Path(tmp) / "clip", args.frames)
        n = read_truth(Path(tmp) / "clip" / "truth.json").n_frames
        if setting is not None:  # both runs with the worker processes started and compiled
            warm, _ = trimmed(SAMPLE, Path(tmp) / "warm", 10)
            timed_run(warm, library, args.workers, Path(tmp) / "cache-warm")
        clock, total, a, t = timed_run(video, library, args.workers, Path(tmp) / "cache")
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
        changed = (None if setting is None else
                   timed_run(video, library, args.workers, Path(tmp) / "cache-setting",
                             setting[1]))
    print(f"{n} frames of the sample, {args.workers} workers, cold cache"
          + ("" if setting is None else " (the workers warmed by 10 frames first)"))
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
    if changed is not None:
        other, seconds = changed[0], changed[1]
        print(f"with {setting[0]} (the same frames, cold):")
        for stage in other.start:
            ms = 1000 * (other.end[stage] - other.start[stage]) / n
            base = 1000 * (clock.end[stage] - clock.start[stage]) / n
            print(f"  {stage:8s} {ms:7.1f} ms/frame ({ms / max(base, 1e-9):.2f} of the default)")
        print(f"  {'total':8s} {1000 * seconds / n:7.1f} ms/frame; ratio to the default "
              f"{seconds / total:.2f}")


if __name__ == "__main__":
    main()
