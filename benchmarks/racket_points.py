"""Points of the user's own skeleton: a racket's butt and head tracked beside the person,
kfstudio against anchored Lucas-Kanade and interpolation from the same key frames.

    .venv/bin/python benchmarks/racket_points.py [--seeds 21 22] [--seconds 8]   # ~4 min

Renders (not panned: the racket's truth needs the person's height in px, which a virtual
camera's zoom would change) hold a racket in the right hand. Its butt and the centre of its
head are computed from the truth's right elbow and wrist exactly as the renderer draws
them (``synth.render._racket``), and added to the truth as two joints of a person + racket
skeleton (butt: parent the right wrist; head: parent the butt). Four key frames (upper and
lower body) at 1/8, 3/8, 5/8 and 7/8 of the clip, made from that truth. Scored on every
other frame: the racket points within 0.2 x the person's box (the issue's measure), their
mean error in px, upper-body PCK@0.2 of the person, and how many tracked points lie
outside the image or further from their parent than 1.5 x the key frames' largest distance
(the limbs rule, ``track.limbs``). Target (the point-tracking issue): kfstudio >= anchored
LK on the racket points, and no point far from its parent.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from kfstudio.analysis import analyse, library_from_truth, track
from kfstudio.io import Truth, open_video, read_truth, write_truth
from kfstudio.model import Skeleton
from kfstudio.synth.sequence import make_sequence
from kfstudio.track.baselines import anchored_lucas_kanade, interpolate_keyframes
from kfstudio.track.metrics import box_size, joint_errors, pck

RACKET = ("racket_butt", "racket_head")
TOL = 1e-4  # a track's joints are float32: a point pulled back to its reach lands within this


def racket_skeleton() -> Skeleton:
    p = Skeleton.person()
    n = len(p.joints)
    wrist = p.joints.index("r_wrist")
    return Skeleton(p.joints + RACKET, p.edges + ((wrist, n), (n, n + 1)),
                    p.parents + (wrist, n), p.upper + (n, n + 1), p.lower,
                    p.mirror + (n, n + 1))


def racket_truth(truth: Truth, person_height: float) -> Truth:
    """The truth with the racket's butt and head centre, as ``synth.render`` draws them."""
    names = truth.joint_names
    e = truth.joints[:, names.index("r_elbow"), :2]
    w = truth.joints[:, names.index("r_wrist"), :2]
    d = (w - e) / np.maximum(np.hypot(*(w - e).T), 1e-9)[:, None]
    hand = w + d * 0.035 * person_height
    ang = np.arctan2(d[:, 1], d[:, 0]) + np.deg2rad(15)
    head = hand + np.column_stack([np.cos(ang), np.sin(ang)]) * 0.175 * person_height
    extra = []
    for p in (hand, head):
        inside = ((p[:, 0] >= 0) & (p[:, 0] < truth.width) & (p[:, 1] >= 0)
                  & (p[:, 1] < truth.height))
        seen = inside & (truth.joints[:, names.index("r_wrist"), 2] > 0)
        extra.append(np.column_stack([p, np.where(seen, 2.0, 0.0)]))
    joints = np.concatenate([truth.joints, np.stack(extra, axis=1)], axis=1)
    return Truth(truth.fps, truth.width, truth.height, tuple(names) + RACKET,
                 truth.edges, joints, truth.boxes, truth.events, truth.source)


def far_points(joints: np.ndarray, keys: dict[int, np.ndarray], sk: Skeleton,
               size: tuple[int, int]) -> int:
    """Tracked points outside the image or further from their parent than 1.5 x the key
    frames' largest distance between the two (beyond float32 rounding, ``TOL``)."""
    w, h = size
    out = 0
    for j, parent in enumerate(sk.parents):
        seen = joints[:, j, 2] > 0
        x, y = joints[:, j, 0], joints[:, j, 1]
        out += int((seen & ((x < 0) | (x >= w) | (y < 0) | (y >= h))).sum())
        if parent < 0:
            continue
        reach = max(np.hypot(*(k[j, :2] - k[parent, :2])) for k in keys.values())
        both = seen & (joints[:, parent, 2] > 0)
        gap = np.hypot(*(joints[:, j, :2] - joints[:, parent, :2]).T)
        out += int((both & (gap > 1.5 * reach * (1 + TOL))).sum())
    return out


def score(pred: np.ndarray, truth: Truth, sk: Skeleton, scored: np.ndarray) -> dict:
    err = joint_errors(pred, truth.joints)[scored]
    size = box_size(truth.boxes)[scored]
    rk = [sk.joints.index(n) for n in RACKET]
    e = err[:, rk]
    ok = np.isfinite(e)
    within = float(((e <= 0.2 * size[:, None]) & ok).sum() / max(ok.sum(), 1))
    upper = [j for j in sk.upper if sk.joints[j] not in RACKET]
    return {"racket": within, "racket_px": float(np.nanmean(np.where(ok, e, np.nan))),
            "upper": pck(pred[scored], truth.joints[scored], truth.boxes[scored], 0.2, upper)}


def run(seed: int, seconds: float, work: Path, workers: int) -> dict:
    folder = work / f"r{seed}"
    make_sequence(folder, seconds=seconds, seed=seed, progress=False)
    plain = read_truth(folder / "truth.json")
    truth = racket_truth(plain, 0.55 * plain.height)  # make_sequence's person height
    write_truth(folder / "racket.json", truth)
    sk = racket_skeleton()
    n = truth.n_frames
    frames = [int(n * (2 * k + 1) / 8) for k in range(4)]
    specs = [(f"{half}_{f}", f, half) for f in frames for half in ("upper", "lower")]
    lib = library_from_truth(folder / "video.mp4", folder / "racket.json",
                             folder / "masks.npz", specs, skeleton=sk)
    a = analyse(folder / "video.mp4", lib, workers=workers, cache_dir=work / "cache")
    kf = track(a, lib, workers=workers).joints.astype(np.float64)
    keys = {f: np.column_stack([truth.joints[f, :, :2], truth.joints[f, :, 2] > 0])
            for f in frames}
    with open_video(folder / "video.mp4") as v:
        lk = anchored_lucas_kanade(list(v), keys)
    interp = interpolate_keyframes(n, keys)
    scored = np.setdiff1d(np.arange(n), frames)
    size = (truth.width, truth.height)
    return {name: {**score(p, truth, sk, scored), "far": far_points(p, keys, sk, size)}
            for name, p in (("kfstudio", kf), ("anchored LK", lk), ("interpolation", interp))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[21, 22])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = {}
        for seed in args.seeds:
            rows[seed] = run(seed, args.seconds, Path(tmp), args.workers)
            for name, r in rows[seed].items():
                print(f"render {seed}, {name}: racket points within 0.2 x box {r['racket']:.3f}"
                      f" (mean error {r['racket_px']:.1f} px), upper-body PCK@0.2 "
                      f"{r['upper']:.3f}, points far from their parent or outside {r['far']}",
                      flush=True)
        for name in ("kfstudio", "anchored LK", "interpolation"):
            mean = np.mean([rows[s][name]["racket"] for s in rows])
            print(f"mean racket points within 0.2 x box, {name}: {mean:.3f}")


if __name__ == "__main__":
    main()
