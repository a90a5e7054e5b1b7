"""A library made on one person's video, used on other people's: real golf swings.

For each labelled golfer of ../shared/data/golf_swings, a library of 4 key frames at its phase
starts (takeaway, backswing, downswing = top, follow-through; upper and lower, with the pose
estimator's joints), used on every golfer (its own swing too, for reference). Prints per pair
the upper-body PCK@0.2 of `kfstudio track` against the estimator's joints, the fit measure
(`kfstudio.track.fit`) and its verdict, and the top of the backswing found by `detect`.

    .venv/bin/python benchmarks/cross_person.py [--libraries 1 2 3] [--targets 1 2 3]
    .venv/bin/python benchmarks/cross_person.py --held-out [--reference DIR]

``--held-out``: the two swings without labels (nothing was tuned on them), the top against
the frame marked by eye; with ``--reference DIR`` (MediaPipe's landmarks for them, written
by ``benchmarks/golf_reference.py``) the tracking is scored too; ``--own-top`` adds one key
frame marked on each swing at its top (the user's next step where a library does not fit).

``--adapt``: each foreign pair again with the library adapted to the target (``kfstudio.adapt``,
what `kfstudio library adapt` and the studio's button do), tracked as it is and after a
simulated user corrects the adapted key frames: every joint of the key frame's half more
than 0.1 x the reference box off is dragged to the reference (one click each; the clicks are
counted). Marking 4 key frames from scratch costs 4 x 14 = 56 clicks, plus finding the frames.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from kfstudio.analysis import analyse, library_from_truth, track
from kfstudio.detection import detect, detect_by_motion
from kfstudio.io import write_truth
from kfstudio.io.shared import (
    GOLF_PHASES,
    read_golf_swing,
    read_mediapipe_csv,
    shared_data_dir,
)
from kfstudio.model import Library
from kfstudio.track.metrics import pck

TOP = "Downswing"  # the top of the backswing: where the downswing starts
FOLLOW = "Follow-through"  # labelled just after the impact
TOLERANCE = 4  # frames either side of a labelled event
# The top of the backswing (the downswing's first frame: the hands at their highest, the
# next frames lower) marked by eye on the swings the data has no labels for, frame by frame
# on crops of the hands: swing6 (a fast swing, 30 fps) at 64 (the hands are highest at
# 62-64 and lower from 65); the unlabelled swing (slowed down) at 180, less sure: the hands
# stay at the top from about 164, the club starts back towards vertical at about 174 and
# the hands are visibly lower from about 182
EYE_TOPS = {"swing6.mp4": 64, "unlabelled_golf_swing.mp4": 180}


def golf_library(number: int, work: Path) -> Library:
    swing = read_golf_swing(number)
    truth = work / f"truth{number}.json"
    write_truth(truth, swing.truth)
    short = {"Takeaway": "takeaway", "Backswing": "backswing", "Downswing": "top",
             "Follow-through": "follow"}
    specs = [(f"{half}_{short[p]}", swing.phases[p], half)
             for half in ("upper", "lower") for p in GOLF_PHASES]
    return library_from_truth(swing.video, truth, None, specs)


def f1(found: list[int], true: list[int], tol: int = TOLERANCE) -> float:
    hit = sum(any(abs(f - t) <= tol for f in found) for t in true)
    good = sum(any(abs(f - t) <= tol for t in true) for f in found)
    p = good / len(found) if found else 0.0
    r = hit / len(true) if true else 0.0
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


def run_pair(lib_no: int, target: int, lib: Library, cache: str, workers: int) -> dict:
    swing = read_golf_swing(target)
    t0 = time.perf_counter()
    a = analyse(swing.video, lib, workers=workers, cache_dir=cache)
    t = track(a, lib, workers=workers)
    seconds = time.perf_counter() - t0
    frames = np.arange(swing.truth.n_frames)
    if lib_no == target:  # its own key frames are not scored
        frames = np.setdiff1d(frames, list(swing.phases.values()))
    sk = lib.skeleton
    score = pck(t.joints[frames], swing.truth.joints[frames], swing.truth.boxes[frames], 0.2,
                sk.upper)
    fit = a.fit(lib)
    out = detect(a, lib, "upper_top")
    events = out["detections"]
    found = [int(e["frame"]) for e in events]
    return {"library": lib_no, "target": target, "pck20_upper": round(score, 3),
            "fit": round(fit.share, 3), "verdict": fit.verdict, "found": _found(fit),
            "top": swing.phases[TOP],
            "top_found": found, "top_scores": [e.get("score") for e in events],
            "top_left_out": [int(e["frame"]) for e in out["rejected"]],
            # the fit at each minimum (1: a key frame agrees there), true or false: what
            # separates a stroke from noise across videos
            "minima_fit": [(int(e["frame"]), e["fit"],
                            abs(int(e["frame"]) - swing.phases[TOP]) <= TOLERANCE)
                           for e in events + out["rejected"]],
            "top_f1": round(f1(found, [swing.phases[TOP]]), 3), "seconds": round(seconds, 1),
            **_by_motion(a, lib, t, swing.phases[TOP], swing.phases[FOLLOW]),
            "frame_fit": np.round(fit.per_frame, 3).tolist(),
            "frame_ok": (_frame_pck(t.joints, swing.truth, sk.upper) >= 0.5).tolist()}


def _found(fit) -> str:
    """The share of searched frames the person finder found the person on (``Fit.found``)."""
    return "-" if fit.found is None else f"{100 * fit.found:.0f}% of searched frames"


def _by_motion(a, lib: Library, t, top: int, follow: int | None = None) -> dict:
    """The top searched by the tracked joints' motion (``detect_by_motion``), and where a
    follow-through label is given, the movement's end (``at="end"``, where the pose
    reaches the follow-through key frame's) against it."""
    out = detect_by_motion(a, lib, t, "upper_top")
    found = [int(e["frame"]) for e in out["detections"]]
    row = {"top_motion_found": found, "top_motion_f1": round(f1(found, [top]), 3),
           "top_motion_progress": [e["progress"] for e in out["detections"]],
           # every movement, kept or left out, with its progress and whether it is the top:
           # what separates a stroke from the rest across videos
           "top_motion_all": [(int(e["frame"]), e["progress"], kept,
                               abs(int(e["frame"]) - top) <= TOLERANCE)
                              for kept, events in ((True, out["detections"]),
                                                   (False, out["rejected"]))
                              for e in events]}
    if follow is not None:
        ends = [int(e["frame"]) for e in
                detect_by_motion(a, lib, t, "upper_top", at="end")["detections"]]
        row.update(follow=follow, follow_motion_found=ends,
                   follow_motion_f1=round(f1(ends, [follow]), 3))
    return row


def held_out(workers: int, cache: str, work: Path, reference: Path | None = None,
             own_top: bool = False) -> None:
    """Every golfer's library on the swings without labels, against EYE_TOPS; with
    ``reference`` (the folder ``benchmarks/golf_reference.py`` wrote: MediaPipe's landmarks
    for these swings, the estimator of the labelled swings' joints) also the tracking's
    upper-body PCK@0.2 (PCK@0.1) against them; with ``own_top`` (needs ``reference``) the
    user's next step instead: one key frame marked on the swing itself at its top (upper
    and lower, the reference's joints), alone and added to each golfer's library."""
    from kfstudio.track.keyframes import merge_libraries

    if own_top and reference is None:
        raise SystemExit("error: --own-top needs --reference (the own key frame's joints)")
    folder = shared_data_dir() / "golf_swings"
    for name, top in EYE_TOPS.items():
        truth = None
        if reference is not None:
            csv = Path(reference) / f"{Path(name).stem}.csv"
            if not csv.exists():
                raise SystemExit(f"error: {csv} is absent: run benchmarks/golf_reference.py "
                                 f"--out {reference}")
            truth, _ = read_mediapipe_csv(folder / name, csv)
        libraries = {f"golfer {n}": golf_library(n, work) for n in (1, 2, 3)}
        scored = np.arange(truth.n_frames) if truth is not None else None
        if own_top:
            truth_path = work / f"reference_{Path(name).stem}.json"
            write_truth(truth_path, truth)
            own = library_from_truth(folder / name, truth_path, None,
                                     [(f"{half}_own", top, half) for half in ("upper", "lower")])
            libraries = {"its own top alone": own,
                         **{f"{k} + its own top": merge_libraries([lib, own])[0]
                            for k, lib in libraries.items()}}
            scored = np.setdiff1d(scored, [top])
        for label, lib in libraries.items():
            a = analyse(folder / name, lib, workers=workers, cache_dir=cache)
            t = track(a, lib, workers=workers)
            fit = a.fit(lib)
            scores = ""
            if truth is not None:
                if truth.n_frames != t.n_frames:
                    raise SystemExit(f"error: the reference has {truth.n_frames} frames, "
                                     f"{name} {t.n_frames}")
                up, f = lib.skeleton.upper, scored
                scores = "upper PCK@0.2 {:.3f} ({:.3f})  ".format(
                    *(pck(t.joints[f], truth.joints[f], truth.boxes[f], alpha, up)
                      for alpha in (0.2, 0.1)))
            events = ""
            if not own_top:
                found = [int(e["frame"]) for e in detect(a, lib, "upper_top")["detections"]]
                m = _by_motion(a, lib, t, top)
                events = (f"  detect {found} F1 {f1(found, [top]):.2f}  by motion "
                          f"{m['top_motion_found']} F1 {m['top_motion_f1']:.2f}")
            print(f"library {label} -> {name} (top {top}, by eye): {scores}fit "
                  f"{fit.share:.2f} ({fit.verdict}; person found on {_found(fit)}){events}",
                  flush=True)


def adapted_pair(lib_no: int, target: int, lib: Library, cache: str, workers: int) -> dict:
    """The foreign library adapted to the target: tracked as adapted, and after a simulated
    user corrects the adapted key frames' joints (see the module's doc)."""
    from dataclasses import replace

    from kfstudio.adapt import adapt_library
    from kfstudio.io.video import open_video
    from kfstudio.track.keyframes import make_keyframe

    swing = read_golf_swing(target)
    a = analyse(swing.video, lib, workers=workers, cache_dir=cache)
    first = track(a, lib, workers=workers)
    adapted, plan = adapt_library(a, lib, first)
    sk, truth = lib.skeleton, swing.truth
    frames = np.arange(truth.n_frames)
    out = {"library": lib_no, "target": target, "frames": {p["name"]: p["frame"] for p in plan}}
    fixed, clicks = [], 0
    with open_video(swing.video) as video:
        for k in adapted.keyframes:
            joints, f = k.joints.copy(), k.frame
            box = truth.boxes[f]
            size = max(box[2] - box[0], box[3] - box[1])
            for j in (sk.upper if k.half == "upper" else sk.lower):
                ref = truth.joints[f, j]
                if ref[2] > 0 and np.hypot(*(joints[j, :2] - ref[:2])) > 0.1 * size:
                    joints[j] = (ref[0], ref[1], 1.0)
                    clicks += 1
            fixed.append(make_keyframe(video[f], joints, name=k.name, half=k.half,
                                       skeleton=sk, source=k.source, frame=f))
    corrected = replace(adapted, keyframes=tuple(fixed))
    for label, library in (("adapted", adapted), ("corrected", corrected)):
        a2 = analyse(swing.video, library, workers=workers, cache_dir=cache)
        t2 = track(a2, library, workers=workers)
        out[f"pck20_upper_{label}"] = round(pck(t2.joints[frames], truth.joints[frames],
                                                truth.boxes[frames], 0.2, sk.upper), 3)
        events = detect(a2, library, "upper_top")["detections"]
        out[f"top_f1_{label}"] = round(f1([int(e["frame"]) for e in events],
                                          [swing.phases[TOP]]), 3)
    out["clicks"] = clicks
    out["pck20_upper_first"] = round(pck(first.joints[frames], truth.joints[frames],
                                         truth.boxes[frames], 0.2, sk.upper), 3)
    return out


def _frame_pck(joints, truth, ids) -> np.ndarray:
    return np.array([pck(joints[f:f + 1], truth.joints[f:f + 1], truth.boxes[f:f + 1], 0.2, ids)
                     for f in range(len(joints))])


def pose2sim_cameras(workers: int) -> None:
    """Camera 1's 4 key frames (upper and lower, OpenPose's joints) on cameras 2-4."""
    from kfstudio.evaluation.cases import pose2sim_case, pose2sim_clip
    from kfstudio.io import read_truth

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        lib = pose2sim_case(work, quick=False).library
        for cam in (1, 2, 3, 4):
            folder = pose2sim_clip(cam, work / f"cam{cam}")
            truth = read_truth(folder / "truth.json")
            a = analyse(folder / "video.mp4", lib, workers=workers,
                        cache_dir=str(work / "cache"))
            t = track(a, lib, workers=workers)
            frames = np.arange(truth.n_frames)
            if cam == 1:
                frames = np.setdiff1d(frames, [k.frame for k in lib.keyframes])
            score = pck(t.joints[frames], truth.joints[frames], truth.boxes[frames], 0.2,
                        lib.skeleton.upper)
            fit = a.fit(lib)
            print(f"Pose2Sim library from camera 1 -> camera {cam}: upper PCK@0.2 "
                  f"{score:.3f}  fit {fit.share:.2f} ({fit.verdict}; person found on "
                  f"{_found(fit)})", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--libraries", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--targets", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", default=None, help="write every pair's figures here")
    parser.add_argument("--cache", default=None,
                        help="results cache to keep between runs (default: a temporary one)")
    parser.add_argument("--pose2sim", action="store_true",
                        help="instead: Pose2Sim, a library from camera 1 (the shipped clip) "
                             "tracking cameras 2-4 (the same person from other viewpoints)")
    parser.add_argument("--merged", action="store_true",
                        help="also: a library of two golfers (library merge) on the third")
    parser.add_argument("--held-out", action="store_true",
                        help="instead: every library on the two swings without labels, "
                             "against the tops marked by eye")
    parser.add_argument("--reference", default=None,
                        help="with --held-out: the folder of benchmarks/golf_reference.py's "
                             "landmarks for those swings, to score the tracking too")
    parser.add_argument("--own-top", action="store_true",
                        help="with --held-out --reference: one key frame marked on each swing "
                             "at its top, alone and added to each golfer's library")
    parser.add_argument("--adapt", action="store_true",
                        help="instead: each foreign pair adapted to the target (library "
                             "adapt), as it is and with its key frames corrected")
    args = parser.parse_args()
    if args.pose2sim:
        return pose2sim_cameras(args.workers)
    if args.held_out:
        with tempfile.TemporaryDirectory() as tmp:
            held_out(args.workers, args.cache or str(Path(tmp) / "cache"), Path(tmp),
                     args.reference and Path(args.reference), args.own_top)
        return None
    if args.adapt:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            for lib_no in args.libraries:
                lib = golf_library(lib_no, work)
                for target in args.targets:
                    if target == lib_no:
                        continue
                    r = adapted_pair(lib_no, target, lib, args.cache or str(work / "cache"),
                                     args.workers)
                    print(f"library golfer {lib_no} -> golfer {target}: upper PCK@0.2 "
                          f"{r['pck20_upper_first']:.3f}, adapted {r['pck20_upper_adapted']:.3f}"
                          f", corrected with {r['clicks']} clicks "
                          f"{r['pck20_upper_corrected']:.3f}; top F1 adapted "
                          f"{r['top_f1_adapted']:.2f}, corrected {r['top_f1_corrected']:.2f}  "
                          f"frames {r['frames']}", flush=True)
        return None
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.merged:
            from kfstudio.track.keyframes import merge_libraries

            golfers = sorted(set(args.libraries) | set(args.targets))
            for target in golfers:
                pair = [g for g in golfers if g != target][:2]
                lib, _ = merge_libraries([golf_library(g, work) for g in pair])
                row = run_pair(-1, target, lib, args.cache or str(work / "cache"), args.workers)
                row["library"] = "+".join(map(str, pair))
                rows.append(row)
                print(f"library golfers {row['library']} -> golfer {target}: upper PCK@0.2 "
                      f"{row['pck20_upper']:.3f}  fit {row['fit']:.2f} ({row['verdict']}; person "
                      f"found on {row['found']})  "
                      f"top {row['top']} found {row['top_found']} F1 {row['top_f1']:.2f}, "
                      f"by motion {row['top_motion_found']} F1 {row['top_motion_f1']:.2f}; "
                      f"follow-through {row['follow']} by motion's end "
                      f"{row['follow_motion_found']} F1 {row['follow_motion_f1']:.2f}  "
                      f"({row['seconds']} s)", flush=True)
        for lib_no in args.libraries:
            lib = golf_library(lib_no, work)
            for target in args.targets:
                row = run_pair(lib_no, target, lib, args.cache or str(work / "cache"), args.workers)
                rows.append(row)
                print(f"library golfer {lib_no} -> golfer {target}: upper PCK@0.2 "
                      f"{row['pck20_upper']:.3f}  fit {row['fit']:.2f} ({row['verdict']}; person "
                      f"found on {row['found']})  "
                      f"top {row['top']} found {row['top_found']} F1 {row['top_f1']:.2f} "
                      f"(left out {len(row['top_left_out'])}), by motion "
                      f"{row['top_motion_found']} F1 {row['top_motion_f1']:.2f}; "
                      f"follow-through {row['follow']} by motion's end "
                      f"{row['follow_motion_found']} F1 {row['follow_motion_f1']:.2f}  "
                      f"({row['seconds']} s)", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows))


if __name__ == "__main__":
    main()
