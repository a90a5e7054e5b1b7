"""Clicks to a good track: kfstudio's correction loop against interpolation and anchored
Lucas-Kanade, with a simulated annotator who knows the truth.

    .venv/bin/python benchmarks/annotation_effort.py [--quick] [--only NAME] [--out DIR]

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

Sequences: the sample, Pose2Sim cam01 and two renders with camera motion (MAX_FRAMES frames
each) and, with the shared data, the three real golf swings (reference joints: a pose
estimator's), each cut to its swing (71, 169 and 231 frames). On each golf swing kfstudio
also starts from another golfer's library (4 phase key frames, upper and lower; no clicks)
instead of the 2 key frames: the annotator's key frames join that library.

Prints one line per sequence, then ``post-start clicks ratio kfstudio/interpolation = R``
(the mean over sequences of kfstudio's clicks after the shared start over the better
interpolation baseline's) and ``post-start clicks ratio kfstudio/anchored = A``, the same
ratios of all clicks, and saves PCK-versus-clicks plots. Targets (the point-tracking issue):
R <= 0.33 on average, and kfstudio's clicks <= the best baseline's on every sequence.
--quick (short clips, the transfer level, two sequences) is a smoke check; --only NAME runs
the sequences whose name contains NAME; --drag 0.04 is an annotator who drags a joint more
than 0.04 x the box off (default 0.05): another path through the rounds, a second sample of
the clicks; --settings NAME=VALUE[,NAME=VALUE...] runs kfstudio
with settings of the method changed (``speed_curve.parse_setting``'s names: the fields of
LocaliseConfig, RegionConfig, PipelineOptions and FusionConfig, e.g. ``detect_stride=5``
or ``interp_coefficients=none``), to see how far
the clicks move with a setting (docs/studio.md).
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from cross_person import golf_library  # benchmarks/: the golfers' phase libraries
from speed_curve import parse_setting

from kfstudio.analysis import analyse, track
from kfstudio.evaluation.cases import POSE2SIM, trimmed
from kfstudio.io import Truth, open_video, read_truth, write_truth
from kfstudio.io.shared import DataMissing, read_golf_swing
from kfstudio.io.video import write_video
from kfstudio.model import Library, Skeleton
from kfstudio.synth.camera import pan_sequence
from kfstudio.synth.sequence import make_sequence
from kfstudio.track.baselines import anchored_lucas_kanade, interpolate_keyframes
from kfstudio.track.corrections import corrected_track
from kfstudio.track.keyframes import make_keyframe
from kfstudio.track.metrics import box_size, joint_errors
from kfstudio.track.pipeline import pinned
from kfstudio.track.suggest import suggest_frame

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "forehand"
DRAG = 0.05      # a joint further off than this x box size is dragged (one click)
MAX_FRAMES = 150  # frames of each sequence (about the swing on the golf swings)
GOLFERS = (1, 2, 3)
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


def _annotator(drag: float) -> None:
    """The annotator of this run (``--drag``)."""
    global DRAG
    DRAG = drag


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


def say(r: Run) -> str:
    return f"{r.total} clicks{'' if r.done else ' (not reached)'} PCK {r.pck[-1]:.3f}"


def post(r: Run) -> int:
    """Clicks after the shared start (the 2 key frames all sides pay for)."""
    return r.total - r.clicks[0]


def record(run: Run, clicks: int, pred, truth, size) -> bool:
    """One round's clicks and PCK@0.1 into ``run``; whether the goal is reached."""
    ok, overall = good(pred, truth.joints, size)
    run.clicks.append(clicks)
    run.pck.append(overall)
    run.done = ok
    return ok


def oracle_loop(predict, truth, rounds: int, pick, start: bool = True) -> Run:
    """The annotator's rounds: ``predict(keys)`` gives the tool's joints from the key frames
    (frame -> joints), ``pick(pred, keys)`` the frame to check next (None: none left).
    ``start``: begin with the 2 shared key frames (else with none, at no click)."""
    size = box_size(truth.boxes)
    keys = start_keys(truth) if start else {}
    run = Run()
    clicks = sum(int((truth.joints[f, :, 2] > 0).sum()) for f in keys)
    for _ in range(rounds + 1):
        pred = predict(keys)
        if record(run, clicks, pred, truth, size):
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


def runner(video: Path, v, level: str, workers: int, cache: Path, base: Library | None,
           setting: dict | None = None):
    """run(keys) -> (kfstudio's track, the analysis's regions) from the key frames ``keys``
    (frame -> joints; upper and lower key frames are made of each) added to ``base``'s
    (another person's library, or none), with the cache; the halves' settings pinned at
    the first run, as the studio does. ``setting``: ``parse_setting``'s ``config``,
    ``region`` and ``options`` in place of the defaults."""
    made = setting or {}
    sk = Skeleton.person() if base is None else base.skeleton
    start = () if base is None else base.keyframes
    settings = {} if base is None or base.settings is None else {"pinned": base.settings}
    images = {}

    def keyframes(f, joints):
        images.setdefault(f, v[f])
        return [make_keyframe(images[f], joints, name=f"{half}_{f}", half=half,
                              skeleton=sk, source=video.name, frame=f)
                for half in ("upper", "lower")]

    def run(keys):
        lib = Library(sk, (*start, *(k for f in sorted(keys) for k in keyframes(f, keys[f]))),
                      settings.get("pinned"))
        if "pinned" not in settings:  # as the studio does at a project's first run
            lib = pinned(lib)
            settings["pinned"] = lib.settings
        a = analyse(video, lib, made.get("options"), workers=workers, cache_dir=cache,
                    config=made.get("config"), region=made.get("region"))
        return track(a, lib, level=level, workers=workers, config=made.get("config"),
                     fusion=made.get("fusion")), a.boxes
    return run


def kfstudio_loop(video: Path, truth, rounds: int, level: str, workers: int, cache: Path,
                  base: Library | None = None, setting: dict | None = None) -> Run:
    """kfstudio in the annotator's rounds: every key frame (upper and lower) re-runs analyse
    and track with the cache; the next frame is ``suggest_frame``'s. With ``base`` (another
    person's library) the rounds start from it instead of the 2 shared key frames, and the
    annotator's key frames join it."""
    boxes = {}
    with open_video(video) as v:
        run = runner(video, v, level, workers, cache, base, setting)

        def predict(keys):
            t, boxes["now"] = run(keys)
            return t.joints.astype(np.float64)

        return oracle_loop(predict, truth, rounds,
                           lambda pred, keys: suggest_frame(pred, boxes["now"], keys),
                           start=base is None)


def corrections_loop(video: Path, truth, rounds: int, level: str, workers: int, cache: Path,
                     base: Library | None = None, setting: dict | None = None) -> Run:
    """kfstudio's annotator who corrects and never promotes: one run from the start (the 2
    shared key frames, or ``base``), then each round at ``suggest_frame``'s frame every joint
    off is dragged (one click each, nothing more) and the frames near it follow
    (``track.corrections``, as in the studio); no matching again."""
    size = box_size(truth.boxes)
    keys = start_keys(truth) if base is None else {}
    clicks = sum(int((truth.joints[f, :, 2] > 0).sum()) for f in keys)
    out = Run()
    with open_video(video) as v:
        first, boxes = runner(video, v, level, workers, cache, base, setting)(keys)

        def frames(a, b):
            return (v[i] for i in range(a, min(b, len(v))))

        fixes: dict = {}
        kept: dict = {}
        seen = set(keys)
        pred = first.joints.astype(np.float64)
        for _ in range(rounds + 1):
            if record(out, clicks, pred, truth, size):
                break
            f = suggest_frame(pred, boxes, seen)
            if f is None:
                break
            seen.add(f)
            joints, dragged = correct(pred[f], truth.joints[f], size[f])
            off = np.flatnonzero(np.any(joints[:, :3] != pred[f, :, :3], axis=1))
            if len(off):
                fixes[f] = {int(j): [float(x) for x in joints[j, :3]] for j in off}
                clicks += dragged
                pred = corrected_track(first, fixes, frames, kept).joints.astype(np.float64)
    return out


def golf_window(number: int, work: Path) -> tuple[Path, int]:
    """Golf swing ``number`` cut to its swing (10 frames before the takeaway to 20 after the
    follow-through starts), as a sequence folder; and the first frame kept."""
    swing = read_golf_swing(number)
    first = max(0, swing.phases["Takeaway"] - 10)
    last = min(swing.truth.n_frames, swing.phases["Follow-through"] + 21)
    out = work / f"golf{number}"
    out.mkdir(parents=True, exist_ok=True)
    with open_video(swing.video) as v:
        write_video(out / "video.mp4", (v[t] for t in range(first, last)), v.fps, v.size)
    t = swing.truth
    write_truth(out / "truth.json", Truth(
        t.fps, t.width, t.height, t.joint_names, t.edges, t.joints[first:last],
        t.boxes[first:last], tuple((f - first, *e) for f, *e in t.events
                                   if first <= f < last), t.source))
    return out / "video.mp4", first


def sequences(work: Path, quick: bool, only: str | None) -> list[tuple[str, Path, Library | None]]:
    """(name, video, foreign library or None) for each run; ``only``: names containing it."""
    n = 60 if quick else MAX_FRAMES
    out = []

    def wanted(name: str) -> bool:
        return only is None or only in name

    if wanted("sample"):
        video, _ = trimmed(SAMPLE, work / "sample", n)
        out.append(("sample (render)", video, None))
    if not quick and wanted("pose2sim"):
        video, _ = trimmed(POSE2SIM, work / "pose2sim", n)
        out.append(("pose2sim cam01 (real)", video, None))
    for seed in ((21,) if quick else (21, 22)):
        name = f"render {seed}, camera motion"
        if wanted(name):
            make_sequence(work / f"r{seed}", progress=False, seconds=n / 25, seed=seed, pan=0.0)
            pan_sequence(work / f"r{seed}", work / f"r{seed}_pan", seed=seed)
            out.append((name, work / f"r{seed}_pan" / "video.mp4", None))
    if quick:
        return out
    for number in GOLFERS:
        name = f"golf swing {number} (real)"
        if not wanted(name):
            continue
        try:
            video, _ = golf_window(number, work)
        except DataMissing as e:
            print(f"{name}: skipped ({e})")
            continue
        out.append((name, video, None))
        other = GOLFERS[number % len(GOLFERS)]  # the next golfer's library: 1->2, 2->3, 3->1
        out.append((f"{name}, golfer {other}'s library as the start", video,
                    pinned(golf_library(other, work))))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--rounds", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=None, help="folder for the PCK-versus-clicks plot")
    parser.add_argument("--only", default=None, metavar="NAME",
                        help="only the sequences whose name contains NAME (e.g. golf)")
    parser.add_argument("--corrections", action="store_true",
                        help="kfstudio's annotator corrects joints and never makes a key "
                             "frame: one run, the frames near each correction fused again")
    parser.add_argument("--drag", type=float, default=DRAG, metavar="FRACTION",
                        help=f"the annotator drags a joint further off than this x the box "
                             f"(default {DRAG}); another value is another annotator, whose "
                             "path through the rounds differs: a second sample of the clicks")
    parser.add_argument("--settings", default=None, metavar="NAME=VALUE[,...]",
                        help="kfstudio's runs with settings of the method changed, e.g. "
                             "detect_stride=5 (the baselines are unchanged)")
    args = parser.parse_args()
    if not 0 < args.drag < 1:
        parser.error(f"--drag needs a fraction in (0, 1), got {args.drag}")
    _annotator(args.drag)
    setting = parse_setting(args.settings)[1] if args.settings else None
    rounds = args.rounds or (4 if args.quick else 40)
    level = "transfer" if args.quick else "full"
    rows, foreign = [], []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        baselines: dict[Path, tuple] = {}
        for name, video, base in sequences(work, args.quick, args.only):
            truth = read_truth(video.parent / "truth.json")
            loop = corrections_loop if args.corrections else kfstudio_loop
            kf = loop(video, truth, rounds, level, args.workers,
                      work / f"cache-{len(rows) + len(foreign)}", base, setting)
            if base is not None:  # the baselines have no library: theirs from the 2 key frames
                _, interp, uniform, lk = baselines[video]
                foreign.append((name, kf, interp, uniform, lk))
                print(f"{name}: kfstudio {say(kf)}; the best baseline from 2 key frames "
                      f"{min(interp.total, uniform.total, lk.total)} clicks", flush=True)
                continue
            with open_video(video) as v:
                frames = list(v)

            def interpolated(k, n=truth.n_frames):
                return interpolate_keyframes(n, k)

            def anchored(k, frames=frames):
                return anchored_lucas_kanade(frames, k)

            interp = oracle_loop(interpolated, truth, rounds, worst_frame(truth))
            uniform = oracle_loop(interpolated, truth, rounds, middle_of_longest_gap)
            lk = oracle_loop(anchored, truth, rounds, worst_frame(truth))
            baselines[video] = (kf, interp, uniform, lk)
            rows.append((name, kf, interp, uniform, lk))
            print(f"{name}: kfstudio {say(kf)}; interpolation at the worst frame {say(interp)}; "
                  f"uniform {say(uniform)}; anchored LK {say(lk)}; after the shared start "
                  f"{post(kf)} / {min(post(interp), post(uniform))} / {post(lk)}", flush=True)
    if rows:
        ratio = np.mean([post(kf) / max(min(post(i), post(u)), 1) for _, kf, i, u, _ in rows])
        ratio_lk = np.mean([post(kf) / max(post(lk), 1) for _, kf, _, _, lk in rows])
        print(f"post-start clicks ratio kfstudio/interpolation = {ratio:.2f}")
        print(f"post-start clicks ratio kfstudio/anchored = {ratio_lk:.2f}")
        ahead = sum(kf.total <= min(i.total, u.total, lk.total) for _, kf, i, u, lk in rows)
        print(f"kfstudio needs no more clicks than the best baseline on {ahead} of {len(rows)}")
        whole = np.mean([kf.total / min(i.total, u.total) for _, kf, i, u, _ in rows])
        whole_lk = np.mean([kf.total / lk.total for _, kf, _, _, lk in rows])
        print(f"all clicks ratio kfstudio/interpolation = {whole:.2f}, "
              f"kfstudio/anchored = {whole_lk:.2f}")
    if foreign:
        ratio = np.mean([kf.total / min(i.total, u.total, lk.total)
                         for _, kf, i, u, lk in foreign])
        print(f"foreign-library start: clicks ratio kfstudio/best baseline from 2 key frames "
              f"= {ratio:.2f}")
    rows += foreign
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
