"""How many people per phase a library needs: rendered Penn Action forehands of the accuracy
report's six target players, tracked with libraries of 1, 2, 4, 6 (or any number of) other
players.

Each key player's library is the report's: four phases of their rendered stroke, upper and
lower (``cases.phase_library``); libraries of several players are merged (``kfstudio
library merge``: several exemplars per phase, the key-frame choice picks one per frame).
The first key player is the report's (Penn 1985, rendered with seed 3); the others are the
first Penn forehands that are neither targets nor in the recognition renders, each rendered
with its own seed (its own clothes and court). Prints upper-body PCK@0.2 (PCK@0.1) of the
default track per target and library, the mean, and the library's fit verdict.

    .venv/bin/python benchmarks/people_per_phase.py [--players 1 2 4 6]   # ~3 min, 2 cores
    .venv/bin/python benchmarks/people_per_phase.py --players 1 2 4 6 8 12  # ~6 min

Needs ../shared/data (Penn Action).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from kfstudio.analysis import analyse, phase_library, track
from kfstudio.evaluation import cases as C
from kfstudio.io.shared import penn_ids
from kfstudio.track.keyframes import merge_libraries
from kfstudio.track.metrics import pck


def key_players(n: int) -> list[int]:
    """The report's key player, then the first Penn forehands used nowhere else."""
    used = {C.PENN_KEY_PLAYER, *C.PENN_TARGETS["full"], *C.PENN_STROKES}
    others = [i for i in penn_ids("tennis_forehand") if i not in used]
    return [C.PENN_KEY_PLAYER, *others[: n - 1]]


def player_library(work: Path, seq: int):
    if seq == C.PENN_KEY_PLAYER:
        return C.penn_key_library(work)
    video, _, masks = C.render(work, f"key{seq}", motion=f"penn:{seq}", seed=seq)
    return phase_library(video, video.parent / "truth.json", masks)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", type=int, nargs="+", default=[1, 2, 4, 6])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        players = key_players(max(args.players))
        libraries = {p: player_library(work, p) for p in players}
        targets = C.penn_cases(work, quick=False)
        print(f"key players in order: {players}; targets: {[c.name for c in targets]}",
              flush=True)
        for n in args.players:
            lib, _ = merge_libraries([libraries[p] for p in players[:n]])
            scores, fine, verdicts = [], [], []
            t0 = time.perf_counter()
            up = lib.skeleton.upper
            for case in targets:
                a = analyse(case.video, lib, workers=args.workers, cache_dir=None)
                t = track(a, lib, workers=args.workers)
                f = case.scored_frames()
                scores.append(pck(t.joints[f], case.truth.joints[f], case.truth.boxes[f], 0.2,
                                  up))
                fine.append(pck(t.joints[f], case.truth.joints[f], case.truth.boxes[f], 0.1,
                                up))
                verdicts.append(a.fit(lib).verdict)
            cells = ", ".join(f"{c.name.split()[-1]} {s:.3f} ({q:.3f}) {v}"
                              for c, s, q, v in zip(targets, scores, fine, verdicts,
                                                    strict=True))
            print(f"{n} player(s) ({len(lib.keyframes)} key frames): mean {np.mean(scores):.3f} "
                  f"({np.mean(fine):.3f}); {cells}  ({time.perf_counter() - t0:.0f} s)",
                  flush=True)


if __name__ == "__main__":
    main()
