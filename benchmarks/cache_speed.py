"""What a re-run costs at the default level: cold, cached with nothing edited, after editing
one key frame, and after switching level, as ratios to the cold run in the same process.

    .venv/bin/python benchmarks/cache_speed.py [--frames 750] [--workers 2]

The sample (trimmed to --frames), its library, a temporary cache. "Edit" moves every joint
of one upper-body key frame (not the head/body trackers' reference) by 2 px: that moves its
head/body quadrangles, which the pruning uses, so its matches are recomputed on every
frame, the chain pass on the frames that chose it, and the fusion. "One joint moved" drags
its racket wrist by 8 px, the usual correction: the matching does not use that joint, so
only its transfer (from the cached correspondences), the chain pass where it changed and
the fusion are recomputed. Targets (the speed issue): cached <= 3 s, edit <= 1/6 of cold.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from kfstudio.analysis import analyse, track
from kfstudio.evaluation.cases import trimmed
from kfstudio.io.library import read_library
from kfstudio.model import Library
from kfstudio.track.pipeline import PipelineOptions
from stage_clock import StageClock

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def run(video, library, cache, workers, level="full") -> tuple[float, dict, dict]:
    clock = StageClock()
    t0 = clock.mark = time.perf_counter()
    a = analyse(video, library, PipelineOptions(prune=level != "transfer"), workers=workers,
                cache_dir=cache, progress=clock)
    clock.mark = time.perf_counter()
    track(a, library, level=level, workers=workers, progress=clock)
    return (time.perf_counter() - t0,
            {**clock.totals, "key frames matched": len(a.recomputed),
             "transferred again": len(a.retransferred)}, clock.seconds())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--frames", type=int, default=750)
    args = parser.parse_args()
    library = read_library(SAMPLE / "library.kfl")
    from kfstudio.track.bodytrack import reference_keyframe

    # not the head/body trackers' reference: editing that one re-tracks the quadrangles and so
    # rematches every key frame (what the pruning depends on)
    ref, _ = reference_keyframe(library.keyframes, library.skeleton)
    k = next(i for i, kf in enumerate(library.keyframes) if kf.half == "upper" and kf is not ref)
    kf = library.keyframes[k]

    def moved(change) -> Library:
        joints = kf.joints.copy()
        change(joints)
        return Library(library.skeleton, tuple(replace(kf, joints=joints) if i == k else x
                                               for i, x in enumerate(library.keyframes)))

    edited = moved(lambda j: j.__setitem__((slice(None), slice(0, 2)), j[:, :2] + 2.0))
    wrist = library.skeleton.index("r_wrist")
    one_joint = moved(lambda j: j.__setitem__((wrist, slice(0, 2)), j[wrist, :2] + 8.0))
    with tempfile.TemporaryDirectory() as tmp:
        video, _ = trimmed(SAMPLE, Path(tmp) / "clip", args.frames)
        cache = Path(tmp) / "cache"
        cold, c_tot, c_sec = run(video, library, cache, args.workers)
        again, a_tot, a_sec = run(video, library, cache, args.workers)
        edit, e_tot, e_sec = run(video, edited, cache, args.workers)
        back, b_tot, b_sec = run(video, library, cache, args.workers)
        joint, j_tot, j_sec = run(video, one_joint, cache, args.workers)
        run(video, library, cache, args.workers)
        level, l_tot, l_sec = run(video, library, cache, args.workers, level="chain")
        size = sum(p.stat().st_size for p in cache.rglob("*") if p.is_file())
    print(f"{args.frames} frames of the sample, {args.workers} workers, default level (full)")
    for label, secs, tot, sec in (
            ("cold", cold, c_tot, c_sec), ("cached, nothing edited", again, a_tot, a_sec),
            (f"one key frame edited ({kf.name})", edit, e_tot, e_sec),
            ("edit undone", back, b_tot, b_sec),
            ("one joint moved (r_wrist, 8 px)", joint, j_tot, j_sec),
            ("level full -> chain", level, l_tot, l_sec)):
        parts = ", ".join(f"{s} {n}" for s, n in tot.items())
        stages = ", ".join(f"{s} {t:.1f}" for s, t in sec.items())
        print(f"  {label:34s} {secs:7.1f} s  ratio to cold {secs / cold:5.3f}  (frames "
              f"recomputed: {parts}; seconds per stage: {stages})")
    print(f"  cache on disk: {size / 2**20:.1f} MiB")


if __name__ == "__main__":
    main()
