"""Every matcher x score: ranking on real Weizmann frames, detection and tracking on the sample.

    .venv/bin/python benchmarks/compare_matchers.py [--skip-sample]

1. Fits the combined score's weight on a rendered training sequence (not the sample).
2. Weizmann (needs ../shared/data): Spearman of d_k(t) against 1 - silhouette IoU after
   centroid alignment, the protocol of the design notes (section 7), for key frames
   eli_jack 1, 8, 15; ido_walk 15; lyova_walk 28; ido -> lyova as is and mirrored.
3. The sample: forehand_start detection F1 (stroke's key frames aligned) and upper-body
   PCK@0.2 (lowest score per frame), with and without mirrored key frames.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from kfstudio.analysis import analyse, track
from kfstudio.cli import main as cli
from kfstudio.detection import detect
from kfstudio.io import open_video, read_truth
from kfstudio.io.library import read_library
from kfstudio.io.shared import DataMissing, read_weizmann_masks, weizmann_frames_dir
from kfstudio.shape import ChamferMatcher, OrderStructureMatcher, ShapeContextMatcher
from kfstudio.shape.edges import edges_from_image
from kfstudio.track.keyframes import with_mirrors
from kfstudio.track.metrics import pck
from kfstudio.track.pipeline import PipelineOptions, score_table
from kfstudio.track.recognise import score_detections

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "forehand"
MATCHERS = {"order": lambda: OrderStructureMatcher(mode="fast"),
            "shape-context": ShapeContextMatcher, "chamfer": ChamferMatcher}


def pose_distance(truth, key_frame: int, ids) -> np.ndarray:
    j = truth.joints[:, list(ids), :2]
    a = j[key_frame] - j[key_frame].mean(axis=0)
    b = j - j.mean(axis=1, keepdims=True)
    return np.linalg.norm(b - a, axis=-1).mean(axis=-1)


def fit_weight(work: Path) -> float:
    clip = work / "train"
    cli(["synth", "--out", str(clip), "--seconds", "16", "--seed", "7",
         "--strokes", "F,F,B,F", "--size", "480x360"])
    truth = read_truth(clip / "truth.json")
    s = truth.events[0][0]
    specs = []
    for name, off in (("a", 0), ("b", 9), ("c", 15), ("d", 20)):
        specs += ["--keyframe", f"{name}:{s + off}:upper"]
    cli(["library", "make", str(clip / "video.mp4"), "--truth", str(clip / "truth.json"),
         "--masks", str(clip / "masks.npz"), *specs, "--out", str(clip / "lib.kfl")])
    lib = read_library(clip / "lib.kfl")
    res = analyse(clip / "video.mp4", lib, PipelineOptions(), workers=2).results
    best = (-2.0, 0.5)
    for w in np.linspace(0, 1, 11):
        table = score_table(res, "combined", w)
        rho = np.mean([spearmanr(table[:, c], pose_distance(truth, k.frame, lib.skeleton.upper))[0]
                       for c, k in enumerate(lib.keyframes)])
        print(f"  w = {w:.1f}: mean Spearman {rho:.3f}")
        best = max(best, (rho, float(w)))
    print(f"fitted combined weight w = {best[1]:.1f} (Spearman {best[0]:.3f})")
    return best[1]


def weizmann_table(weight: float) -> None:
    try:
        cases = [("eli_jack", "eli_jack", f, False) for f in (1, 8, 15)]
        cases += [("ido_walk", "ido_walk", 15, False), ("lyova_walk", "lyova_walk", 28, False),
                  ("ido->lyova", "lyova_walk", 15, False), ("mirrored ido->lyova", "lyova_walk",
                                                            15, True)]
        data = {}
        for name in ("eli_jack", "ido_walk", "lyova_walk"):
            masks = read_weizmann_masks(name)
            with open_video(weizmann_frames_dir(name)) as v:
                frames = [v[i] for i in range(min(len(v), len(masks)))]
            data[name] = (masks[: len(frames)], frames)
    except DataMissing as exc:
        print(f"Weizmann skipped: {exc}")
        return

    def edges(name, t):
        masks, frames = data[name]
        ys, xs = np.nonzero(masks[t])
        box = (xs.min() - 6, ys.min() - 6, xs.max() + 7, ys.max() + 7)
        return edges_from_image(frames[t], box, step=3)

    def iou_curve(key_mask, masks):
        out = []
        ky, kx = np.nonzero(key_mask)
        for m in masks:
            ys, xs = np.nonzero(m)
            dy, dx = round(ys.mean() - ky.mean()), round(xs.mean() - kx.mean())
            shifted = np.roll(np.roll(key_mask, dy, 0), dx, 1)
            out.append((shifted & m).sum() / max((shifted | m).sum(), 1))
        return np.array(out)

    print("\nWeizmann, Spearman of the score against 1 - silhouette IoU (higher is better)")
    groups = ["eli_jack", "ido_walk", "lyova_walk", "ido->lyova", "mirrored ido->lyova"]
    print(f"{'matcher / score':28s}" + "".join(f"{g:>21s}" for g in groups))
    for mname, make in MATCHERS.items():
        m = make()
        rows = {s: {g: [] for g in groups} for s in ("residual", "own", "combined")}
        for group, target, kf, mirror in cases:
            src = "ido_walk" if group.endswith("ido->lyova") else target
            key = edges(src, kf)
            key_mask = data[src][0][kf]
            if mirror:
                axis = 0.5 * (key.points[:, 0].min() + key.points[:, 0].max())
                key = key.mirrored(axis)
                key_mask = key_mask[:, ::-1]
            prepared = m.prepare_many([key])[0]
            masks, frames = data[target]
            res = [m.match(prepared, edges(target, t)) for t in range(len(frames))]
            d = np.array([r.distance for r in res])
            o = np.array([r.own_cost for r in res])
            truth = 1 - iou_curve(key_mask, masks)
            comb = weight * d / np.median(d) + (1 - weight) * o / np.median(o)
            for s, v in (("residual", d), ("own", o), ("combined", comb)):
                rows[s][group].append(spearmanr(v, truth)[0])
        for s, vals in rows.items():
            print(f"{mname + ' / ' + s:28s}" + "".join(f"{np.mean(vals[g]):21.2f}" for g in groups))


def sample_table(weight_note: str) -> None:
    lib = read_library(SAMPLE / "library.kfl")
    truth = read_truth(SAMPLE / "truth.json")
    events = truth.event_frames("forehand_start")
    print(f"\nsample: forehand_start F1 (aligned key frames) and upper PCK@0.2 ({weight_note})")
    for mname in MATCHERS:
        for mirror in (False, True):
            library = with_mirrors(lib) if mirror else lib
            with tempfile.TemporaryDirectory() as cache:
                res = analyse(SAMPLE / "video.mp4", library, PipelineOptions(matcher=mname),
                              workers=2, cache_dir=cache)
            for score in ("residual", "own", "combined"):
                found = [d["frame"] for d in detect(res, library, score=score)["detections"]]
                f1 = score_detections(found, events)["f1"]
                t = track(res, library, score=score)
                p = pck(t.joints, truth.joints, truth.boxes, 0.2, lib.skeleton.upper)
                print(f"  {mname:14s} {score:9s} mirrored={int(mirror)}  F1 {f1:.2f}  "
                      f"PCK@0.2 upper {p:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-sample", action="store_true")
    parser.add_argument("--weight", type=float, default=None, help="skip the fit")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as work:
        weight = args.weight if args.weight is not None else fit_weight(Path(work))
    weizmann_table(weight)
    if not args.skip_sample:
        sample_table(f"combined weight {weight:.1f}")


if __name__ == "__main__":
    main()
