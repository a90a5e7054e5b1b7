"""Golf swings of other golfers, rendered from Penn Action's real swing motion: tracking and
the swing's events with a library from one golfer, and from several.

Each golfer's swing is rendered with a club on a course (``penn:ID`` motion, Penn's "back"
view: from behind, as the real swings of ../shared/data/golf_swings are filmed). A library
holds key frames at the address, the top of the backswing, the impact and the finish
(upper and lower; ``cases.penn_golf_library``); libraries of several golfers are merged
(``kfstudio library merge``). The six target golfers (``cases.PENN_GOLF_TARGETS``) are in
none of them, and nothing was tuned on any of these swings. Per library size and target:

- upper-body PCK@0.2 (PCK@0.1) of `kfstudio track` (default), against the key-frame copy
  and Lucas-Kanade from frame 0 (the baselines a user would run without own key frames);
- the fit's verdict;
- the top of the backswing (the downswing's first frame) and the impact, within +/- 4
  frames of the labels (``synth.motion.golf_frames``): by `detect` (the distance curves of
  the top key frame) and by `detect --by motion` (the movement from the top key frame's
  pose towards the impact's: the top at its onset, the impact at its end, where the pose
  reaches the impact key frame's, and at its fastest frame). The downswings last about 5
  frames at 25 fps, so the summary gives the F1 at +/- 2 frames too.

    .venv/bin/python benchmarks/penn_golf.py [--golfers 1 2 4] [--quick] [--view right]

About 3 min on 2 cores for 1 2 4 (renders included). Needs ../shared/data.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from cross_person import f1  # benchmarks/: F1 at +/- 4 frames, as there

from kfstudio.analysis import analyse, track
from kfstudio.detection import detect, detect_by_motion
from kfstudio.evaluation import cases as C
from kfstudio.io import open_video
from kfstudio.io.shared import penn_ids, read_penn
from kfstudio.track.baselines import keyframe_copy, lucas_kanade
from kfstudio.track.keyframes import merge_libraries
from kfstudio.track.metrics import pck


def key_golfers(n: int) -> list[int]:
    """The report's key golfer, then the first back-view swings used nowhere else."""
    used = {C.PENN_GOLF_KEY, *C.PENN_GOLF_TARGETS["full"]}
    others = [i for i in penn_ids("golf_swing") if i not in used and read_penn(i).view == "back"]
    return [C.PENN_GOLF_KEY, *others[: n - 1]]


def run_target(case, lib, workers: int) -> dict:
    a = analyse(case.video, lib, workers=workers, cache_dir=None)
    t = track(a, lib, workers=workers)
    f, up, truth = case.scored_frames(), lib.skeleton.upper, case.truth

    def score(joints, alpha):
        return pck(joints[f], truth.joints[f], truth.boxes[f], alpha, up)

    copy = keyframe_copy(t.chosen, t.halves, lib, a.boxes)
    start = np.asarray(truth.joints[0], dtype=np.float64)
    start = np.column_stack([start[:, :2], np.ones(len(start)), np.ones(len(start))])
    with open_video(case.video) as video:
        lk = lucas_kanade(iter(video), start)
    top = [int(truth.event_frames("swing_top")[0])]
    impact = [int(truth.event_frames("swing_impact")[0])]
    curves = [int(e["frame"]) for e in detect(a, lib, "upper_top")["detections"]]
    onset = [e["frame"] for e in detect_by_motion(a, lib, t, "upper_top")["detections"]]
    peak = [e["frame"] for e in
            detect_by_motion(a, lib, t, "upper_top", at="peak")["detections"]]
    end = [e["frame"] for e in
           detect_by_motion(a, lib, t, "upper_top", at="end")["detections"]]
    return {"pck20": score(t.joints, 0.2), "pck10": score(t.joints, 0.1),
            "copy": score(copy, 0.2), "lk": score(lk, 0.2),
            "verdict": a.fit(lib).verdict,
            "top": top[0], "impact": impact[0], "curves": curves, "onset": onset,
            "peak": peak, "end": end, "f1_curves": f1(curves, top),
            "f1_top": f1(onset, top), "f1_impact": f1(end, impact),
            "f1_impact_peak": f1(peak, impact),
            # the Penn swings' downswings last about 5 frames at 25 fps: the same at +/- 2
            "f1_top_2": f1(onset, top, 2), "f1_impact_2": f1(end, impact, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--golfers", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--quick", action="store_true", help="one target golfer")
    ap.add_argument("--view", default="back",
                    help="the targets' view in Penn Action: back (default: the report's six "
                         "golfers) or another (right, left, front: the first six swings of "
                         "that view, a view the library's golfers were not seen from)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        golfers = key_golfers(max(args.golfers))
        libraries = {g: C.penn_golf_library(work, g) for g in golfers}
        view = None
        if args.view != "back":
            view = tuple(i for i in penn_ids("golf_swing") if read_penn(i).view == args.view)
            if not view:
                raise SystemExit(f"error: no Penn golf swing is seen from {args.view!r}")
            view = view[:1 if args.quick else 6]
        targets = C.penn_golf_cases(work, args.quick, libraries[golfers[0]], view)
        print(f"key golfers in order: {golfers}; targets: {[c.name for c in targets]}",
              flush=True)
        for n in args.golfers:
            lib, _ = merge_libraries([libraries[g] for g in golfers[:n]])
            t0 = time.perf_counter()
            rows = []
            for case in targets:
                r = run_target(case, lib, args.workers)
                rows.append(r)
                print(f"  {n} golfer(s) -> {case.name}: PCK@0.2 {r['pck20']:.3f} "
                      f"({r['pck10']:.3f}), key-frame copy {r['copy']:.3f}, LK from frame 0 "
                      f"{r['lk']:.3f}, {r['verdict']}; top {r['top']}: curves {r['curves']} "
                      f"F1 {r['f1_curves']:.2f}, by motion {r['onset']} F1 {r['f1_top']:.2f}; "
                      f"impact {r['impact']}: by motion's end {r['end']} F1 "
                      f"{r['f1_impact']:.2f} (its peak {r['peak']} F1 "
                      f"{r['f1_impact_peak']:.2f})",
                      flush=True)
            mean = {k: float(np.mean([r[k] for r in rows]))
                    for k in ("pck20", "pck10", "copy", "lk", "f1_curves", "f1_top",
                              "f1_impact", "f1_impact_peak", "f1_top_2", "f1_impact_2")}
            print(f"{n} golfer(s) ({len(lib.keyframes)} key frames), mean of "
                  f"{len(rows)}: PCK@0.2 {mean['pck20']:.3f} ({mean['pck10']:.3f}), "
                  f"key-frame copy {mean['copy']:.3f}, LK from frame 0 {mean['lk']:.3f}; "
                  f"top F1 curves {mean['f1_curves']:.2f}, by motion {mean['f1_top']:.2f}; "
                  f"impact F1 by motion's end {mean['f1_impact']:.2f} (its peak "
                  f"{mean['f1_impact_peak']:.2f}); at +/- 2 frames top "
                  f"{mean['f1_top_2']:.2f}, impact {mean['f1_impact_2']:.2f} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
