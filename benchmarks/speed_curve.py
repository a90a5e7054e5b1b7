"""Accuracy against speed: every K-th frame tracked (``kfstudio.preview``, the frames between
filled in) for K = 1 (the full default run, cold), 2, 3, 4 and 8.

On the sample (with forehand-start detection, F1 at +/- 3 frames, the key frames' own stroke
left out as in the accuracy report), Pose2Sim cam01 panned, render 21 panned and, with
../shared/data, golf swings 1-3 and Pose2Sim cam02 / cam03 panned (own key frames): ms per
frame and upper-body PCK@0.2 per K, and the default the issue's rule picks: the fastest K
whose PCK@0.2 is within 0.005 of K = 1's on every clip and whose detection F1 is K = 1's.

    .venv/bin/python benchmarks/speed_curve.py [--every 1 2 3 4 8]   # ~25 min on 2 cores
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from kfstudio.analysis import analyse, track
from kfstudio.detection import detect
from kfstudio.evaluation.cases import Case, camera_motion_cases, sample_case
from kfstudio.evaluation.recognition import key_stroke_starts, scored
from kfstudio.preview import preview
from kfstudio.track.metrics import pck


def golf(work: Path) -> list[Case]:
    sys.path.insert(0, str(Path(__file__).parent))
    from fusion_fit import golf_cases

    return golf_cases(work)


def run(case: Case, every: int, workers: int, work: Path):
    """(analysis, track, seconds) of the case at step ``every`` (1: the full run)."""
    t0 = time.perf_counter()
    if every == 1:
        a = analyse(case.video, case.library, workers=workers, cache_dir=None)
        t = track(a, case.library, workers=workers)
    else:
        a, t = preview(case.video, case.library, every, workers=workers)
    return a, t, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, nargs="+", default=[1, 2, 3, 4, 8])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    steps = sorted(set(args.every) | {1})
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cases = [sample_case(work, False), *golf(work), *camera_motion_cases(work, False)]
        pcks: dict[str, dict[int, float]] = {}
        f1s: dict[int, float] = {}
        print("clip, then per K: ms/frame, upper PCK@0.2 (PCK@0.1)", flush=True)
        for case in cases:
            f = case.scored_frames()
            up = case.library.skeleton.upper
            cells = []
            for k in steps:
                a, t, seconds = run(case, k, args.workers, work)
                score = pck(t.joints[f], case.truth.joints[f], case.truth.boxes[f], 0.2, up)
                fine = pck(t.joints[f], case.truth.joints[f], case.truth.boxes[f], 0.1, up)
                pcks.setdefault(case.name, {})[k] = score
                cells.append(f"K={k}: {1000 * seconds / case.truth.n_frames:.0f} ms, "
                             f"{score:.3f} ({fine:.3f})")
                if case.name == "sample":
                    found = [d["frame"] for d in detect(a, case.library)["detections"]]
                    events = [int(e) for e in case.truth.event_frames("forehand_start")]
                    f1s[k] = scored(found, events, key_stroke_starts(case, "forehand_start"))[
                        "f1"]
                    cells[-1] += f", F1 {f1s[k]:.2f}"
            print(f"{case.name}: " + "; ".join(cells), flush=True)
        ok = [k for k in steps
              if all(p[k] >= p[1] - 0.005 for p in pcks.values()) and f1s.get(k) == f1s.get(1)]
        print(f"the rule's default: K = {max(ok)} (steps that keep every clip within 0.005 "
              f"and the sample's F1: {ok})")


if __name__ == "__main__":
    main()
