"""Recognition and tracking accuracy on the shipped sample, closed loop against open loop.

    .venv/bin/python benchmarks/pipeline_sample.py [--workers 2]

Prints forehand_start detection precision/recall/F1 (+/- 3 frames) for each score and
detector, PCK@0.1/0.2 of the upper and lower body for each key-frame choice, and the
open-loop baseline (transfer from the previous frame) and key-frame copy on the same frames.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from kfstudio.analysis import analyse, track
from kfstudio.detection import detect
from kfstudio.io import open_video, read_truth
from kfstudio.io.library import read_library
from kfstudio.track.metrics import pck
from kfstudio.track.openloop import open_loop
from kfstudio.track.pipeline import PipelineOptions
from kfstudio.track.recognise import score_detections

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def row(name, pred, truth, sk):
    figs = [pck(pred, truth.joints, truth.boxes, a, ids) for ids in (sk.upper, sk.lower)
            for a in (0.1, 0.2)]
    print(f"  {name:34s} upper {figs[0]:.3f} / {figs[1]:.3f}   lower {figs[2]:.3f} / {figs[3]:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    library = read_library(SAMPLE / "library.kfl")
    truth = read_truth(SAMPLE / "truth.json")
    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        result = analyse(SAMPLE / "video.mp4", library, PipelineOptions(), workers=args.workers,
                         cache_dir=cache)
        dt = time.perf_counter() - t0
    n = truth.n_frames
    print(f"matched {n} frames x {len(library.keyframes)} key frames in {dt:.1f} s "
          f"({1000 * dt / n:.0f} ms per frame with {args.workers} workers, localisation included)")
    events = truth.event_frames("forehand_start")
    print(f"\nforehand_start detection, {len(events)} true starts (+/- 3 frames): P / R / F1")
    for score in ("own", "residual"):
        for single in (False, True):
            found = [d["frame"] for d in detect(result, library, score=score,
                                                single=single)["detections"]]
            s = score_detections(found, events)
            how = "forehand_start curve alone" if single else "stroke's key frames aligned"
            print(f"  {score:8s} {how:28s} {s['precision']:.2f} / {s['recall']:.2f} / "
                  f"{s['f1']:.2f}   ({s['found']} found)")
    sk = library.skeleton
    print("\ntracking PCK@0.1 / PCK@0.2")
    for markov in (False, True):
        t = track(result, library, markov=markov)
        row("closed loop, " + ("Markov chain" if markov else "lowest distance"), t.joints,
            truth, sk)
    t = track(result, library)
    copy = t.joints.copy()
    for h, ids in enumerate((sk.upper, sk.lower)):
        copy[:, list(ids), :3] = np.stack([library.keyframes[c].joints
                                           for c in t.chosen[:, h]])[:, list(ids)]
    row("key-frame copy (no transfer)", copy, truth, sk)
    boxes = np.asarray(t.meta["boxes"])
    t0 = time.perf_counter()
    with open_video(SAMPLE / "video.mp4") as video:
        ol = open_loop(iter(video), boxes, library, t.joints[0], PipelineOptions())
    dt = time.perf_counter() - t0
    row(f"open loop from frame 0 ({1000 * dt / n:.0f} ms/frame)", ol, truth, sk)
    half = n // 2
    print(f"  open loop, first / second half upper PCK@0.2: "
          f"{pck(ol[:half], truth.joints[:half], truth.boxes[:half], 0.2, sk.upper):.3f} / "
          f"{pck(ol[half:], truth.joints[half:], truth.boxes[half:], 0.2, sk.upper):.3f}")


if __name__ == "__main__":
    main()
