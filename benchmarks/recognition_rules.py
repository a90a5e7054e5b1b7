"""Variants of the stroke rule on the same curves: tuning renders apart from held-out ones.

    .venv/bin/python benchmarks/recognition_rules.py [--workers 2]

Matches (order structure, default options; ``--own-inlier none`` for the own cost over
every pair) the sample, the report's
three renders, the mixed-stroke render (seed 14) and two tuning renders mixing forehands,
backhands and serves (seeds 31, 32) once with the sample's library, and the report's Penn
stroke sequences (other players' real strokes; with the shared data) with their key
player's library, then scores forehand-start detection
(+/- 3 frames, the key frames' own stroke not scored) for several ways of combining the
stroke's key-frame curves and several prominences. "o" counts other strokes' starts that a
detection sits on. Pick a rule on the tuning renders only; the others are held out.
"""

from __future__ import annotations

import argparse
import pickle
import tempfile
from pathlib import Path

import numpy as np

from kfstudio.analysis import analyse
from kfstudio.detection import stroke_keyframes
from kfstudio.evaluation import cases as C
from kfstudio.evaluation.recognition import key_stroke_starts, scored
from kfstudio.io.library import read_library
from kfstudio.io.shared import DataMissing
from kfstudio.shape.match import OWN_INLIER
from kfstudio.track import recognise as R
from kfstudio.track.pipeline import PipelineOptions, score_table

TUNING = {31: 1, 32: -1}  # seed: the mixed stroke order, forwards or backwards
RULES = ("mean", "drop-first", "max", "mean+max", "second-worst")
SCORES = ("own", "residual", "combined")  # the curves: track.pipeline.score_table
PROMINENCES = (0.6, 1.0, 1.5)


def rule_score(table: np.ndarray, idx, offsets, rule: str) -> np.ndarray:
    s = np.stack([R.read_at_offset(R.normalised_curve(table[:, i]), off)
                  for i, off in zip(idx, offsets, strict=True)])
    return {"mean": lambda: s.mean(0), "drop-first": lambda: s[1:].mean(0),
            "max": lambda: s.max(0), "mean+max": lambda: 0.5 * (s.mean(0) + s.max(0)),
            "second-worst": lambda: np.sort(s, 0)[-2]}[rule]()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--save", help="also write the curves and events (pickle) here")
    parser.add_argument("--own-inlier", default=str(OWN_INLIER),
                        help="the order matcher's own cost over pairs within this x the key "
                             "frame's height of the median displacement "
                             "(OrderStructureMatcher.inlier; 'none': every pair)")
    args = parser.parse_args()
    library = read_library(C.SAMPLE / "library.kfl")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cases = [C.sample_case(work, False), *C.rendered_recognition_cases(work, False)]
        try:  # real stroke motion of other players (held out; needs the shared data)
            penn = C.penn_recognition_cases(work, False)
        except DataMissing:
            penn = []
        for seed, way in TUNING.items():
            video, truth, _ = C.render(work, f"tune{seed}", seconds=C.MIXED_SECONDS,
                                       seed=seed, strokes=list(C.MIXED_STROKES[::way]))
            cases.append(C.Case(f"tuning {seed}", video, truth, library, "tuning"))
        inlier = None if args.own_inlier.lower() == "none" else float(args.own_inlier)
        options = PipelineOptions(own_inlier=inlier)
        tables = {}
        for case in cases + penn:
            print(f"matching {case.name}", flush=True)
            analysis = analyse(case.video, case.library, options, workers=args.workers,
                               cache_dir=str(work / "cache"))
            tables[case.name] = ({s: score_table(analysis.results, s) for s in SCORES}, case)
    if args.save:
        with open(args.save, "wb") as f:
            pickle.dump({n: (t, [(int(e), lab) for e, lab in c.truth.events],
                             key_stroke_starts(c, "forehand_start"))
                         for n, (t, c) in tables.items()}, f)
    for score_name, rule, prom in ((s, r, p) for s in SCORES for r in RULES
                                   for p in PROMINENCES):
        parts = []
        for name, (by_score, case) in tables.items():
            idx, offsets = stroke_keyframes(case.library, case.library.keyframes[0].name)
            score = rule_score(by_score[score_name], idx, offsets, rule)
            frames = R.find_minima(score, min_separation=R.stroke_length([0, *offsets]),
                                   prominence=prom)
            events = [int(f) for f in case.truth.event_frames("forehand_start")]
            r = scored([int(f) for f in frames], events,
                       key_stroke_starts(case, "forehand_start"))
            other = sum(any(abs(f - e) <= 3 for f in frames)
                        for e, lab in case.truth.events if lab != "forehand_start")
            parts.append(f"{name}: F1 {r['f1']:.2f} P {r['precision']:.2f} "
                         f"R {r['recall']:.2f} o{other}")
        print(f"{score_name:8s} {rule:12s} prominence {prom}: " + " | ".join(parts))

if __name__ == "__main__":
    main()
