"""Worth of each localisation level (paper section 5), measured on ground truth.

    .venv/bin/python benchmarks/localise_ablation.py [--penn 2060,2080] [--params P.json]

Sequences: the shipped sample (its library) and rendered strokes of Penn Action players
(key frames at four phases of each stroke, upper and lower body; needs ../shared/data).
Levels are cumulative: transfer only, + pruning V by the head/body quadrangles, + the chain
prior with backward simulation, + colour. Prints PCK@0.2 of the upper and lower body, the
mean pixel error per joint and the cost per frame of each level, and the ratio of the
errors to transfer only (the baseline run in the same process).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from kfstudio.analysis import analyse, phase_library, track
from kfstudio.cli import main as cli_main
from kfstudio.io import read_truth
from kfstudio.io.library import read_library
from kfstudio.io.params import read_params
from kfstudio.io.shared import DataMissing, penn_ids
from kfstudio.track.config import LEVELS
from kfstudio.track.metrics import joint_errors, pck
from kfstudio.track.pipeline import PipelineOptions

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def penn_clip(seq_id: int, out: Path):
    """Render a Penn stroke and make its library: key frames at four phases of the stroke."""
    cli_main(["synth", "--out", str(out), "--motion", f"penn:{seq_id}", "--seed", "3"])
    library = phase_library(out / "video.mp4", out / "truth.json", out / "masks.npz")
    return out / "video.mp4", library, read_truth(out / "truth.json")


def evaluate(video, library, truth, workers: int, cache: str, learnt=None) -> dict[str, dict]:
    out = {}
    sk = library.skeleton
    results = {}
    for prune in (False, True):
        t0 = time.perf_counter()
        results[prune] = analyse(video, library, PipelineOptions(prune=prune), workers=workers,
                                 cache_dir=cache)
        results[prune] = (results[prune], time.perf_counter() - t0)
    runs = [(level, level, None) for level in LEVELS]
    if learnt is not None:
        runs.append(("learnt", "full", learnt))
    for name, level, config in runs:
        analysis, t_match = results[level != "transfer"]
        t0 = time.perf_counter()
        t = track(analysis, library, level=level, config=config)
        dt = t_match + time.perf_counter() - t0
        err = joint_errors(t.joints, truth.joints)
        out[name] = {
            "upper": pck(t.joints, truth.joints, truth.boxes, 0.2, sk.upper),
            "lower": pck(t.joints, truth.joints, truth.boxes, 0.2, sk.lower),
            "error": np.nanmean(err, axis=0),
            "ms": 1000 * dt / truth.n_frames,
        }
    return out


def report(name: str, figs: dict, joints) -> None:
    print(f"\n{name}")
    base = figs["transfer"]["error"]
    print(f"  {'level':9s} {'PCK@0.2 up':>10s} {'low':>6s} {'mean px':>8s} {'x base':>7s} "
          f"{'ms/frame':>9s}  per joint px: " + " ".join(f"{j[:7]:>7s}" for j in joints))
    for level, f in figs.items():
        e = f["error"]
        print(f"  {level:9s} {f['upper']:10.3f} {f['lower']:6.3f} {np.nanmean(e):8.2f} "
              f"{np.nanmean(e) / np.nanmean(base):7.2f} {f['ms']:9.0f}  "
              + " ".join(f"{v:7.1f}" for v in e))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--penn", default="2060,2080,2100,2120",
                        help="Penn Action forehand sequence ids to render")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--params", help="also run full with these (learnt) parameters")
    args = parser.parse_args()
    learnt = read_params(args.params) if args.params else None
    library = read_library(SAMPLE / "library.kfl")
    joints = library.skeleton.joints
    with tempfile.TemporaryDirectory() as tmp:
        figs = evaluate(SAMPLE / "video.mp4", library, read_truth(SAMPLE / "truth.json"),
                        args.workers, f"{tmp}/cache", learnt)
        report("sample_data/forehand (750 frames)", figs, joints)
        try:
            ids = [int(v) for v in args.penn.split(",")]
            available = set(penn_ids())
        except DataMissing as exc:
            print(f"\nPenn Action strokes skipped: {exc}")
            return
        for seq in ids:
            if seq not in available:
                print(f"\nPenn {seq}: not in the shared data, skipped")
                continue
            video, lib, truth = penn_clip(seq, Path(tmp) / f"penn{seq}")
            figs = evaluate(video, lib, truth, args.workers, f"{tmp}/cache", learnt)
            report(f"Penn Action {seq}, rendered ({truth.n_frames} frames)", figs, joints)


if __name__ == "__main__":
    main()
