"""How much of a library's loss on other people's videos is left and right: the rendered Penn
players of the accuracy report tracked with a merged library of N other players, scored as
tracked and with each frame's left and right joints swapped wherever that scores better (an
oracle), and the drags a user would need with and without the studio's swap key (S).

    .venv/bin/python benchmarks/sides_oracle.py [--players 4]   # ~4 min on 2 cores

Per target: upper-body PCK@0.2 as tracked and with the oracle's swaps, and the drags that
put every upper-body joint within DRAG x the box on every frame (the correction loop's
annotator, one click a joint), without and with S used where it saves drags (one click).
Needs ../shared/data (Penn Action). docs/cross-person.md, "Several exemplars placed at
once", and docs/studio.md report its figures.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from people_per_phase import key_players, player_library

from kfstudio.analysis import analyse, track
from kfstudio.evaluation import cases as C
from kfstudio.track.keyframes import merge_libraries
from kfstudio.track.metrics import box_size, joint_errors

DRAG = 0.05  # as benchmarks/annotation_effort.py's annotator


def swapped(joints: np.ndarray, mirror) -> np.ndarray:
    """(N, J, >=2) joints with every joint at its other side's place."""
    return np.asarray(joints)[:, list(mirror)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        lib, _ = merge_libraries([player_library(work, p) for p in key_players(args.players)])
        up = list(lib.skeleton.upper)
        rows = []
        for case in C.penn_cases(work, quick=False):
            a = analyse(case.video, lib, workers=args.workers, cache_dir=None)
            t = track(a, lib, workers=args.workers)
            f = case.scored_frames()
            truth, size = case.truth.joints[f], box_size(case.truth.boxes[f])[:, None]
            err = joint_errors(t.joints[f], truth)[:, up] / size
            err_s = joint_errors(swapped(t.joints[f], lib.skeleton.mirror), truth)[:, up] / size
            seen = np.isfinite(err)
            ok, ok_s = (err <= 0.2) & seen, (err_s <= 0.2) & seen
            best = np.where((ok_s.sum(1) > ok.sum(1))[:, None], ok_s, ok)
            drags = ((err > DRAG) & seen).sum(1)
            drags_s = ((err_s > DRAG) & seen).sum(1) + 1  # the swap is a click too
            row = (ok.sum() / seen.sum(), best.sum() / seen.sum(), drags.sum(),
                   np.minimum(drags, drags_s).sum())
            rows.append(row)
            print(f"{case.name}: PCK@0.2 {row[0]:.3f}, sides swapped by the oracle "
                  f"{row[1]:.3f}; drags {row[2]}, with S {row[3]}", flush=True)
        m = np.array(rows, np.float64)
        print(f"{args.players} players' library, mean of {len(rows)}: PCK@0.2 {m[:, 0].mean():.3f}"
              f", with the oracle's swaps {m[:, 1].mean():.3f}; drags {m[:, 2].sum():.0f}, "
              f"with S {m[:, 3].sum():.0f}")


if __name__ == "__main__":
    main()
