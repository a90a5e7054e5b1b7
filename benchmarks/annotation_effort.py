"""Clicks to a good track: kfstudio's correction loop against interpolation and anchored
Lucas-Kanade, with a simulated annotator who knows the truth.

    .venv/bin/python benchmarks/annotation_effort.py [--quick] [--out docs/results]

Both sides start from the same 2 key frames (the first and last frame, every joint placed:
one click each). Each round the annotator goes to the frame the tool suggests and drags
every joint more than 0.05 x max(box width, height) off (one click per joint), plus one
click to make the frame a key frame; the tool re-runs. It stops when PCK@0.1 over the whole
sequence is >= 0.95 and no frame is below 0.8 (or after --rounds rounds).

- kfstudio: suggestions from ``track.suggest`` (uncertainty x distance from the anchors),
  the default level, a per-user-style cache so a round recomputes only what the new key
  frame changes; key frames carry joints only (no traced silhouette), as a user makes them.
- interpolation (CVAT-style, linear between key frames): the next key frame at the frame
  of largest interpolation error (an oracle: the best a user could do), and, as a second
  baseline, at uniform spacing (the middle of the longest gap).
- anchored Lucas-Kanade (forwards and backwards from every key frame, blended): the next
  key frame at its largest error.

Prints one line per sequence, then ``clicks ratio kfstudio/interpolation = R`` (the mean
over sequences of kfstudio's clicks over the better interpolation baseline's) and the same
against anchored Lucas-Kanade, and the lowest ratio any tool could reach from the shared
start (the 2 key frames' clicks over the baseline's total); saves PCK-versus-clicks plots.
Target (studio issue): R <= 0.33. --quick (short clips, the transfer level, two sequences)
is a smoke check.
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kfstudio.analysis import analyse, track
from kfstudio.evaluation.cases import POSE2SIM, trimmed
from kfstudio.io import open_video, read_truth
from kfstudio.model import Library, Skeleton
from kfstudio.synth.camera import pan_sequence
from kfstudio.synth.sequence import make_sequence
from kfstudio.track.baselines import anchored_lucas_kanade, interpolate_keyframes
from kfstudio.track.keyframes import make_keyframe
from kfstudio.track.metrics import box_size, joint_errors
from kfstudio.track.suggest import suggest_frame

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "forehand"
DRAG = 0.05      # a joint further off than this x box size is dragged (one click)
PCK_ALPHA, PCK_ALL, PCK_FRAME = 0.1, 0.95, 0.8


@dataclass
class Run:
    clicks: list[int] = field(default_factory=list)   # after each round
    pck: list[float] = field(default_factory=list)
    done: bool = False

    @property
    def total(self) -> int:
        return self.clicks[-1]


def frame_pck(pred, truth, size) -> np.ndarray:
    err = joint_errors(pred, truth)
    ok = np.isfinite(err)
    hit = (err <= PCK_ALPHA * size[:, None]) & ok
    return hit.sum(axis=1) / np.maximum(ok.sum(axis=1), 1)


def good(pred, truth, size) -> tuple[bool, float]:
    per = frame_pck(pred, truth, size)
    err = joint_errors(pred, truth)
    ok = np.isfinite(err)
    overall = float(((err <= PCK_ALPHA * size[:, None]) & ok).sum() / max(ok.sum(), 1))
    return overall >= PCK_ALL and per.min() >= PCK_FRAME, overall


def correct(pred_f, truth_f, size_f) -> tuple[np.ndarray, int]:
    """The annotator at one frame: the joints dragged onto the truth, and the clicks."""
    joints = np.array(pred_f[:, :3], np.float64)
    joints[:, 2] = np.where(truth_f[:, 2] > 0, 1.0, 0.0)
    err = np.hypot(*(pred_f[:, :2] - truth_f[:, :2]).T)
    off = (truth_f[:, 2] > 0) & (err > DRAG * size_f)
    joints[off, :2] = truth_f[off, :2]
    return joints, int(off.sum())


def start_keys(truth) -> dict[int, np.ndarray]:
    n = truth.n_frames
    return {f: np.column_stack([truth.joints[f, :, :2], (truth.joints[f, :, 2] > 0)])
            for f in (0, n - 1)}


def oracle_loop(predict, truth, rounds: int, pick) -> Run:
    """The annotator's rounds: ``predict(keys)`` gives the tool's joints from the key frames
    (frame -> joints), ``pick(pred, keys)`` the frame to check next (None: none left)."""
    size = box_size(truth.boxes)
    keys = start_keys(truth)
    run = Run()
    clicks = sum(int((truth.joints[f, :, 2] > 0).sum()) for f in keys)
    for _ in range(rounds + 1):
        pred = predict(keys)
        ok, overall = good(pred, truth.joints, size)
        run.clicks.append(clicks)
        run.pck.append(overall)
        if ok:
            run.done = True
            break
        f = pick(pred, keys)
        if f is None:
            break
        keys[f], dragged = correct(pred[f], truth.joints[f], size[f])
        clicks += dragged + 1
    return run


def worst_frame(truth):
    size = box_size(truth.boxes)

    def pick(pred, keys):
        err = joint_errors(pred, truth.joints) / size[:, None]
        score = np.nanmean(np.where(np.isfinite(err), err, np.nan), axis=1)
        score[list(keys)] = -np.inf
        return int(np.nanargmax(score))
    return pick


def middle_of_longest_gap(pred, keys):
    k = sorted(keys)
    gaps = [(b - a, a, b) for a, b in itertools.pairwise(k) if b - a > 1]
    if not gaps:
        return None
    _, a, b = max(gaps)
    return (a + b) // 2


def kfstudio_loop(video: Path, truth, rounds: int, level: str, workers: int, cache: Path,
                  ) -> Run:
    """kfstudio in the annotator's rounds: every key frame (upper and lower) re-runs analyse
    and track with the cache; the next frame is ``suggest_frame``'s."""
    sk = Skeleton.person()
    boxes = {}
    with open_video(video) as v:
        images = {}

        def keyframes(f, joints):
            images.setdefault(f, v[f])
            return [make_keyframe(images[f], joints, name=f"{half}_{f}", half=half,
                                  skeleton=sk, source=video.name, frame=f)
                    for half in ("upper", "lower")]

        def predict(keys):
            lib = Library(sk, tuple(k for f in sorted(keys) for k in keyframes(f, keys[f])))
            a = analyse(video, lib, workers=workers, cache_dir=cache)
            boxes["now"] = a.boxes
            return track(a, lib, level=level, workers=workers).joints.astype(np.float64)

        return oracle_loop(predict, truth, rounds,
                           lambda pred, keys: suggest_frame(pred, boxes["now"], keys))


def sequences(work: Path, quick: bool) -> list[tuple[str, Path]]:
    n = 60 if quick else 150
    out = []
    video, _ = trimmed(SAMPLE, work / "sample", n)
    out.append(("sample (render)", video))
    if not quick:
        video, _ = trimmed(POSE2SIM, work / "pose2sim", n)
        out.append(("pose2sim cam01 (real)", video))
    for seed in ((21,) if quick else (21, 22)):
        make_sequence(work / f"r{seed}", progress=False, seconds=n / 25, seed=seed, pan=0.0)
        pan_sequence(work / f"r{seed}", work / f"r{seed}_pan", seed=seed)
        out.append((f"render {seed}, camera motion", work / f"r{seed}_pan" / "video.mp4"))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--rounds", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=None, help="folder for the PCK-versus-clicks plot")
    args = parser.parse_args()
    rounds = args.rounds or (4 if args.quick else 40)
    level = "transfer" if args.quick else "full"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name, video in sequences(work, args.quick):
            truth = read_truth(video.parent / "truth.json")
            kf = kfstudio_loop(video, truth, rounds, level, args.workers, work / "cache")
            with open_video(video) as v:
                frames = list(v)
            def interpolated(k, n=truth.n_frames):
                return interpolate_keyframes(n, k)

            def anchored(k, frames=frames):
                return anchored_lucas_kanade(frames, k)

            interp = oracle_loop(interpolated, truth, rounds, worst_frame(truth))
            uniform = oracle_loop(interpolated, truth, rounds, middle_of_longest_gap)
            lk = oracle_loop(anchored, truth, rounds, worst_frame(truth))
            rows.append((name, kf, interp, uniform, lk))

            def say(r):
                return f"{r.total} clicks{'' if r.done else ' (not reached)'} PCK {r.pck[-1]:.3f}"

            print(f"{name}: kfstudio {say(kf)}; interpolation at the worst frame {say(interp)}; "
                  f"uniform {say(uniform)}; anchored LK {say(lk)}", flush=True)
    ratio = np.mean([kf.total / min(i.total, u.total) for _, kf, i, u, _ in rows])
    ratio_lk = np.mean([kf.total / lk.total for _, kf, _, _, lk in rows])
    # both sides pay for the same 2 starting key frames: no tool can need fewer clicks
    floor = np.mean([kf.clicks[0] / min(i.total, u.total) for _, kf, i, u, _ in rows])
    print(f"clicks ratio kfstudio/interpolation = {ratio:.2f}")
    print(f"clicks ratio kfstudio/anchored LK = {ratio_lk:.2f}")
    print(f"lowest ratio the shared starting key frames allow (their clicks over the better "
          f"interpolation baseline's) = {floor:.2f}")
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, len(rows), figsize=(4 * len(rows), 3.4), squeeze=False)
        for ax, (name, *runs) in zip(axes[0], rows, strict=True):
            for r, label in zip(runs, ("kfstudio", "interpolation (worst frame)",
                                       "interpolation (uniform)", "anchored LK"), strict=True):
                ax.plot(r.clicks, r.pck, marker=".", label=label)
            ax.axhline(PCK_ALL, color="grey", lw=0.8, ls="--")
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("clicks")
            ax.set_ylabel("PCK@0.1")
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        Path(args.out).mkdir(parents=True, exist_ok=True)
        fig.savefig(Path(args.out) / "annotation_effort.png", dpi=110)


if __name__ == "__main__":
    main()
