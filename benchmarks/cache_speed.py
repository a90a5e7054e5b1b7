"""What a re-run costs at the default level: cold, cached with nothing edited, after editing
one key frame, and after switching level, as ratios to the cold run in the same process.

    .venv/bin/python benchmarks/cache_speed.py [--frames 750] [--workers 2]

The sample (trimmed to --frames), its library, a temporary cache. "Edit" moves every joint
of one upper-body key frame (not the head/body trackers' reference) by 2 px: that moves its
head/body quadrangles, which the pruning uses, so its matches are recomputed on every
frame, the chain pass on the frames that chose it, and the fusion. "One joint moved" drags
its racket wrist by 8 px, the usual correction: the matching does not use that joint, so
only its transfer (from the cached correspondences), the chain pass where it changed and
the fusion are recomputed. "One key frame added": the library without its last upper key
frame, its settings fixed (``track.pipeline.pinned``, as the studio does at a half's first
run), run cold, then with that key frame added: only the new one is matched; beside it the
same with the settings derived from the key frames (every key frame of the half matched
again, as before), and what the fixed settings cost in accuracy (upper-body PCK@0.2 against
the sample's truth, both runs). Targets (the speed issue): cached <= 3 s, edit and added
key frame <= 1/6 of cold.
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
from kfstudio.io.library import read_library
from kfstudio.model import Library
from kfstudio.track.metrics import pck
from kfstudio.track.pipeline import PipelineOptions, pinned

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def run(video, library, cache, workers, level="full", out=None) -> tuple[float, dict, dict]:
    clock = StageClock()
    t0 = clock.mark = time.perf_counter()
    a = analyse(video, library, PipelineOptions(prune=level != "transfer"), workers=workers,
                cache_dir=cache, progress=clock)
    clock.mark = time.perf_counter()
    t = track(a, library, level=level, workers=workers, progress=clock)
    if out is not None:
        out.append(t)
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
    added: list = []
    with tempfile.TemporaryDirectory() as tmp:
        video, truth = trimmed(SAMPLE, Path(tmp) / "clip", args.frames)
        cache = Path(tmp) / "cache"
        cold, c_tot, c_sec = run(video, library, cache, args.workers)
        again, a_tot, a_sec = run(video, library, cache, args.workers)
        edit, e_tot, e_sec = run(video, edited, cache, args.workers)
        back, b_tot, b_sec = run(video, library, cache, args.workers)
        joint, j_tot, j_sec = run(video, one_joint, cache, args.workers)
        run(video, library, cache, args.workers)
        level, l_tot, l_sec = run(video, library, cache, args.workers, level="chain")
        size = sum(p.stat().st_size for p in cache.rglob("*") if p.is_file())
        # a key frame added: settings fixed (the studio's) against derived (as before)
        last = max(i for i, x in enumerate(library.keyframes) if x.half == "upper")
        base = Library(library.skeleton, tuple(x for i, x in enumerate(library.keyframes)
                                               if i != last))
        fixed = pinned(base)
        grown_fixed = replace(fixed, keyframes=library.keyframes)
        tracks: list = []
        for label, before, after in (("fixed", fixed, grown_fixed),
                                     ("derived", base, library)):
            c = Path(tmp) / f"cache-{label}"
            base_s, _, _ = run(video, before, c, args.workers)
            add_s, add_tot, add_sec = run(video, after, c, args.workers, out=tracks)
            added.append((label, base_s, add_s, add_tot, add_sec))
        frames = np.arange(truth.n_frames)
        scores = [pck(t.joints[frames], truth.joints[frames], truth.boxes[frames], 0.2,
                      library.skeleton.upper) for t in tracks]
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
    for label, base_s, add_s, tot, sec in added:
        parts = ", ".join(f"{s} {n}" for s, n in tot.items())
        stages = ", ".join(f"{s} {t:.1f}" for s, t in sec.items())
        print(f"  one key frame added, settings {label:8s} {add_s:7.1f} s  ratio to cold "
              f"{add_s / cold:5.3f}  (its base cold {base_s:.1f} s; frames recomputed: "
              f"{parts}; seconds per stage: {stages})")
    print(f"  upper-body PCK@0.2 with the key frame added: settings fixed {scores[0]:.4f}, "
          f"derived {scores[1]:.4f}")


if __name__ == "__main__":
    main()
