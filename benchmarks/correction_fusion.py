"""A correction fused near it against the whole video fused again: seconds, agreement, and
what the correction does for its neighbours.

On the shipped sample (and the three golf swings of ../shared/data with their own 4 key
frames, with --golf) the default run, then ROUNDS corrections as a user makes them: at the
frame whose upper body is worst (not a key frame, not corrected yet), every joint further
than DRAG x the person's box off is put on the truth. After each one, in the same process:

- window: ``track.corrections.corrected_track`` (the frames near the corrections fused
  again; windows fused before are kept, as in the studio);
- whole: ``corrected_reference`` (the whole video fused again with every correction);
- laid over: the corrections alone, the frames near them unchanged (the studio before).

Prints per round the seconds of each, the window's frames, the largest difference between
window and whole (px, and x the region's height) and upper-body PCK@0.1 of each, then the
ratio whole / window of the time. On these clips (150-750 frames) a window with its growth
and margins is often over half the video, which is then fused whole
(``track.corrections.WHOLE_SHARE``); ``--long K`` adds the sample played K times over (a
video of K x 750 real frames, the run's fusion inputs repeated with it), where the window
is a small part of the video.

    .venv/bin/python benchmarks/correction_fusion.py [--golf] [--long 8] [--rounds K]
    # ~3 min for the sample and the golf swings on 2 cores, ~4 min more with --long 8
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from preview_speed import clips  # benchmarks/: the sample and the golf swings

from kfstudio.analysis import analyse, own_keyframes, track
from kfstudio.io.video import open_video
from kfstudio.track.corrections import corrected_reference, corrected_track
from kfstudio.track.metrics import box_size, joint_errors, pck

DRAG = 0.05  # as benchmarks/annotation_effort.py: a joint further off is dragged
ROUNDS = 6


def worst_frame(t, truth, upper, skip) -> int:
    err = joint_errors(t.joints, truth.joints) / box_size(truth.boxes)[:, None]
    err = np.nanmean(np.where(truth.joints[:, upper, 2] > 0, err[:, upper], np.nan), axis=1)
    err[list(skip)] = -1
    return int(np.nanargmax(err))


def played_over(name, video, run, truth, k: int, work: Path):
    """The sample's video, run and truth K times over (a long video of real frames)."""
    from dataclasses import replace

    from kfstudio.io.video import write_video

    path = work / f"{name}_x{k}.mp4"
    with open_video(video) as reader:
        frames = [reader[i] for i in range(len(reader))]
        write_video(path, (f for _ in range(k) for f in frames), reader.fps, reader.size)
    g = run.fusion_input
    tile = lambda x: None if x is None else np.concatenate([x] * k)  # noqa: E731
    given = replace(g, joints=tile(g.joints), provenance=tile(g.provenance),
                    boxes=tile(g.boxes), spread=tile(g.spread))
    long_run = replace(run, joints=tile(run.joints), provenance=tile(run.provenance),
                       chosen=tile(run.chosen), distances=tile(run.distances),
                       fusion_input=given)
    long_truth = replace(truth, joints=tile(truth.joints), boxes=tile(truth.boxes))
    # its own track: the repeated inputs fused as a run would (the cut from the last frame
    # to the first is in the video now)
    with open_video(path) as reader:
        def frames(s, e):
            return (reader[i] for i in range(s, min(e, len(reader))))
        fused = corrected_reference(long_run, {}, frames).joints
    return path, replace(long_run, joints=fused), long_truth


def rounds(name, video, run, truth, upper, keys, n_rounds: int) -> list[tuple[float, float]]:
    """The corrections one by one; (window, whole) seconds per round."""
    size = box_size(truth.boxes)
    fixes: dict = {}
    kept: dict = {}
    out = []

    def score(joints):
        return pck(joints, truth.joints, truth.boxes, 0.1, upper)

    print(f"{name}: {run.n_frames} frames, upper PCK@0.1 {score(run.joints):.3f}")
    height = run.fusion_input.boxes[:, 3] - run.fusion_input.boxes[:, 1]
    with open_video(video) as reader:
        def frames(s, e):
            return (reader[i] for i in range(s, min(e, len(reader))))

        for r in range(n_rounds):
            f = worst_frame(run, truth, upper, keys | set(fixes))
            off = np.hypot(*(run.joints[f, :, :2] - truth.joints[f, :, :2]).T)
            fix = {j: [*map(float, truth.joints[f, j, :2]), 1.0] for j in range(len(off))
                   if truth.joints[f, j, 2] > 0 and off[j] > DRAG * size[f]}
            if not fix:
                break
            fixes[f] = fix
            t0 = time.perf_counter()
            local = corrected_track(run, fixes, frames, kept)
            t_local = time.perf_counter() - t0
            t0 = time.perf_counter()
            whole = corrected_reference(run, fixes, frames)
            t_whole = time.perf_counter() - t0
            laid = corrected_track(run, fixes, None)
            out.append((t_local, t_whole))
            diff = np.hypot(*(local.joints[:, :, :2] - whole.joints[:, :, :2]).T)
            changed = np.flatnonzero(np.any(local.joints != run.joints, axis=(1, 2)))
            print(f"  round {r + 1}: frame {f}, {len(fix)} joints; window {t_local:.2f} s "
                  f"({len(changed)} frames changed, {changed.min()}-{changed.max()}), whole "
                  f"{t_whole:.2f} s; largest difference {np.nanmax(diff):.2f} px "
                  f"({np.nanmax(diff / height):.4f} x height); PCK@0.1 laid over "
                  f"{score(laid.joints):.3f}, window {score(local.joints):.3f}, whole "
                  f"{score(whole.joints):.3f}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--golf", action="store_true", help="also the golf swings (shared data)")
    ap.add_argument("--long", type=int, default=0, metavar="K",
                    help="also the sample played K times over")
    ap.add_argument("--rounds", type=int, default=ROUNDS)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    times: dict[str, list] = {"clips": [], "long": []}
    with tempfile.TemporaryDirectory() as tmp:
        for name, video, lib, truth in clips(args.golf, Path(tmp)):
            upper = list(lib.skeleton.upper)
            a = analyse(video, lib, workers=args.workers, cache_dir=Path(tmp) / name)
            run = track(a, lib, workers=args.workers)
            keys = set(own_keyframes(lib, video))
            times["clips"] += rounds(name, video, run, truth, upper, keys, args.rounds)
            if name == "sample" and args.long > 1:
                path, long_run, long_truth = played_over(name, video, run, truth, args.long,
                                                         Path(tmp))
                n = run.n_frames
                long_keys = {f + i * n for f in keys for i in range(args.long)}
                times["long"] += rounds(f"{name} x{args.long}", path, long_run, long_truth,
                                        upper, long_keys, min(args.rounds, 3))
    for what, got in times.items():
        if got:
            w, h = np.mean(got, axis=0)
            print(f"{what}: mean seconds window {w:.2f}, whole {h:.2f}; "
                  f"ratio whole / window = {h / w:.1f}")


if __name__ == "__main__":
    main()
