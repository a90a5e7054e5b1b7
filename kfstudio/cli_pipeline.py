"""CLI commands of the batch side: library, detect, track, export, batch."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .cli_common import CliError, count, output_file, positive_int
from .io.export import FORMATS as EXPORT_FORMATS
from .io.poses import ALL_FORMATS
from .track.config import LEVEL_HELP, LEVELS, PREVIEW_EVERY, PREVIEW_FRAMES

MATCH_HELP = "matcher: order (order structure, the paper's), shape-context or chamfer"


def _options(args):
    from .track.pipeline import PipelineOptions

    return PipelineOptions(matcher=args.matcher, mode=args.mode,
                           prune=getattr(args, "localise", "full") != "transfer")


def _config(args):
    from .io.params import read_params
    from .track.config import LocaliseConfig

    return read_params(args.params) if getattr(args, "params", None) else LocaliseConfig()


def _runnable(args, library):
    """The library as the run uses it: with key frames (else a CliError), mirrored with
    ``--mirror``."""
    from .track.keyframes import with_mirrors

    if not library.keyframes:
        raise CliError(f"{getattr(args, 'library', 'the library')}: the library has no key "
                       "frames (make them in the studio, or with kfstudio library make)")
    return with_mirrors(library) if args.mirror else library


def _analyse(args, library):
    from .analysis import analyse
    from .io.video import open_video

    library = _runnable(args, library)
    from .track.pool import memory_workers

    with open_video(args.video) as v:
        n, size = len(v), v.size
    fit = memory_workers(args.workers, size)
    if fit < args.workers:
        print(f"note: {size[0]}x{size[1]} frames: {fit} process instead of {args.workers}, "
              "to stay under 1 GB of memory")
    cache = _cache(args)
    user = _user_boxes(args, n)
    update, close = _stages(Path(args.video).name)
    try:
        analysis = analyse(args.video, library, _options(args), workers=args.workers,
                           cache_dir=cache, config=_config(args), progress=update,
                           user_boxes=user, region=_region(args))
    finally:
        close()
    print(region_summary(analysis))
    return library, analysis


def _size(text: str) -> int:
    import argparse

    from .io.cache import parse_size

    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_cache_max(p) -> None:
    p.add_argument("--cache-max", type=_size, default=None, metavar="SIZE",
                   help="the cache's cap, e.g. 500M or 4G (default 2G or KFSTUDIO_CACHE_MAX); "
                        "least recently used entries go first")


def _cache(args):
    """The cache folder: --cache, else the per-user cache (never beside the input)."""
    from .io.cache import results_cache_dir

    return None if args.no_cache else Path(args.cache or results_cache_dir())


def _user_boxes(args, n_frames: int):
    from .io.boxes import read_boxes

    return read_boxes(args.boxes, n_frames) if getattr(args, "boxes", None) else None


def _region(args):
    from .track.region import RegionConfig

    return RegionConfig(detect=getattr(args, "detect_people", "always"),
                        refit=not getattr(args, "no_region_fit", False))


def _stages(name: str):
    """A progress bar per stage of ``analyse`` and ``track`` (region, body, match, chain,
    fuse), each opened when its stage reports first. The stages run one after another, so
    a new stage's bar closes the others: one bar is drawn at a time, and a log that is not
    a terminal gets no cursor movements between bars."""
    from tqdm import tqdm

    bars: dict = {}

    def update(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage)
        if bar is None:
            for other in bars.values():
                other.close()
            bars.clear()
            bar = bars[stage] = tqdm(total=total or None, desc=f"{stage} {name}", unit="frame")
        bar.update(done - bar.n)

    def close() -> None:
        for bar in bars.values():
            bar.close()

    return update, close


def region_summary(analysis) -> str:
    """One line: where the region came from and how many frames held no edge points."""
    names = analysis.regions.source_names()
    counts = ", ".join(f"{s} {names.count(s)}" for s in dict.fromkeys(names))
    empty = analysis.empty_frames()
    line = (f"region: {counts}; mean confidence {float(analysis.regions.confidence.mean()):.2f}"
            f"; {len(empty)} of {len(names)} frames without edge points in the region")
    if len(empty):
        line += " (first: " + ", ".join(map(str, empty[:8].tolist())) + ")"
    found = analysis.regions.found_share()
    if found is not None:  # nothing anchors the region: how much the person finder saw
        searched = int(np.sum(analysis.regions.searched))
        line += (f"; the person finder found the person on {round(found * searched)} of the "
                 f"{searched} frames it searched")
    fitted = analysis.regions.fitted
    if fitted is not None:
        line += (f"; regions fitted to the key frames' look: x{fitted[0]:.2f}, moved "
                 f"{fitted[2]:+.2f}, {fitted[1]:+.2f} of their height (right, down)")
    return line


def _add_run_options(p) -> None:
    p.add_argument("--matcher", default="order", choices=["order", "shape-context", "chamfer"],
                   help=MATCH_HELP)
    p.add_argument("--mode", default="fast", choices=["fast", "exact"],
                   help="order-structure mode (default fast)")
    p.add_argument("--workers", type=positive_int, default=2,
                   help="processes across frames (default 2)")
    p.add_argument("--cache", default=None,
                   help="cache folder (default: the per-user cache, ~/.cache/kfstudio/results "
                        "on Linux)")
    p.add_argument("--no-cache", action="store_true", help="recompute everything")
    add_cache_max(p)
    p.add_argument("--mirror", action="store_true",
                   help="also match every key frame's mirror image (left-handed players, the "
                        "other walking direction); off by default: it did not help on the sample")
    p.add_argument("--localise", default="full", choices=list(LEVELS),
                   help="joint localisation: " + "; ".join(f"{k}: {v}"
                                                         for k, v in LEVEL_HELP.items())
                   + " (default full)")
    p.add_argument("--params", default=None,
                   help="localisation parameters (JSON from 'kfstudio learn'; default: "
                        "the hand-set ones)")
    p.add_argument("--boxes", default=None, metavar="FILE",
                   help="person boxes you know (CSV frame,x0,y0,x1,y1 or COCO bbox JSON): "
                        "anchors of the region of interest on their frames (batch: a folder "
                        "of VIDEO_STEM.csv or .json files)")
    p.add_argument("--detect-people", default="always", choices=["always", "auto", "never"],
                   help="HOG person finder for the region (auto: only when no own key frame "
                        "or box anchors it; default always)")
    p.add_argument("--no-fuse", action="store_true",
                   help="do not fuse the joints over time with their optical flow")
    p.add_argument("--no-region-fit", action="store_true",
                   help="on a video without its own key frames, keep the person finder's "
                        "regions instead of scaling and shifting them to look most like the "
                        "library's key frames (docs/cross-person.md)")
    p.add_argument("--no-place", action="store_true",
                   help="where no key frame agrees with a frame, keep the matcher's choice and "
                        "transfer instead of the key frame the region looks like, placed on "
                        "it (better on the rendered Penn players, worse on real golfers: "
                        "docs/cross-person.md)")


def _cmd_library_info(args) -> int:
    from .io.library import read_library

    lib = read_library(args.library)
    print(f"{args.library}: {len(lib.keyframes)} key frames, skeleton of "
          f"{len(lib.skeleton.joints)} joints ({', '.join(lib.skeleton.joints)})")
    for k in lib.keyframes:
        seen = int((k.joints[:, 2] > 0).sum())
        print(f"  {k.name:24s} {k.half:5s} {Path(k.source).name or '-'}:{k.frame:<6d} "
              f"{len(k.edges):4d} edge points, step {k.step}, {seen} joints"
              + (" (mirrored)" if k.mirrored else ""))
    return 0


def _cmd_library_merge(args) -> int:
    from .io.library import read_library, write_library
    from .track.keyframes import merge_libraries

    if len(args.libraries) < 2:
        raise CliError("give two or more libraries to merge")
    try:
        merged, notes = merge_libraries([read_library(p) for p in args.libraries])
    except ValueError as exc:
        raise CliError(str(exc)) from None
    for note in notes:
        print(f"note: {note}")
    write_library(args.out, merged)
    sources = sorted({Path(k.source).name for k in merged.keyframes})
    print(f"wrote {len(merged.keyframes)} key frames from {len(sources)} videos "
          f"({', '.join(sources)}) to {args.out}")
    return 0


def _cmd_library_adapt(args) -> int:
    from .adapt import adapt_library
    from .analysis import track
    from .io.library import read_library, write_library

    library = read_library(args.library)
    library, analysis = _analyse(args, library)
    update, close = _stages(Path(args.video).name)
    try:
        first = track(analysis, library, level=args.localise, config=_config(args),
                      fuse=not args.no_fuse, workers=args.workers, progress=update)
    finally:
        close()
    try:
        adapted, plan = adapt_library(analysis, library, first)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    write_library(args.out, adapted)
    print(f"the library's fit before: {first.meta['fit']['message']}")
    for p in plan:
        print(f"  {p['name']:24s} {p['half']:5s} -> frame {p['frame']:<6d} "
              f"(looks {p['look']:.2f} from the key frame)")
    print(f"wrote {len(adapted.keyframes)} key frames of {Path(args.video).name} to "
          f"{args.out}: their joints are the first pass's; check them (kfstudio studio "
          f"{args.video} --library {args.out}) before tracking with it")
    return 0


def _cmd_library_make(args) -> int:
    from .analysis import library_from_truth
    from .io.library import write_library

    specs = []
    for spec in args.keyframe:
        try:
            name, frame, half = spec.split(":")
            specs.append((name, int(frame), half))
        except ValueError:
            raise CliError(f"--keyframe takes NAME:FRAME:HALF, got {spec!r}") from None
    from .io.poses import parse_joint_map
    from .io.skeleton import skeleton_file_or_person

    notes: list[str] = []
    try:
        library = library_from_truth(args.video, args.truth, args.masks, specs,
                                     skeleton=skeleton_file_or_person(args.skeleton),
                                     joint_map=parse_joint_map(args.joint_map), notes=notes)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    for note in notes:
        print(f"note: {note}")
    write_library(args.out, library)
    print(f"wrote {len(library.keyframes)} key frames to {args.out}")
    return 0


def _cmd_import(args) -> int:
    from .io.library import read_library
    from .io.poses import parse_joint_map, read_poses, to_track
    from .io.skeleton import skeleton_file_or_person
    from .io.track import write_track
    from .io.video import open_video

    with open_video(args.video) as v:
        n, fps, (w, h) = len(v), v.fps, v.size
    skeleton = (read_library(args.library).skeleton if args.library
                else skeleton_file_or_person(args.skeleton))
    poses = read_poses(args.poses, args.format, n_frames=n, openpose_model=args.openpose_model,
                       track_name=args.track_name, instance=args.instance)
    try:
        track = to_track(poses, skeleton, parse_joint_map(args.joint_map), fps=fps,
                         video=str(Path(args.video).resolve()))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    track.meta.update({"width": w, "height": h})
    for note in track.meta["import_notes"]:
        print(f"note: {note}")
    write_track(args.out, track)
    seen = int((track.provenance > 0).any(axis=1).sum())
    print(f"imported {poses.source}: {seen} of {n} frames with joints -> {args.out}")
    return 0


def _cmd_detect(args) -> int:
    from .detection import detect, merge_events
    from .io.atomic import write_text_atomic
    from .io.library import read_library
    from .track.fit import FIT_PAIRS

    if len(args.library) > 1 and args.keyframe:
        raise CliError("--keyframe names one library's key frame; give one --library with it")
    if args.by == "match" and args.at != "onset":
        raise CliError("--at says where in a movement --by motion reports it; "
                       "give --by motion with it")
    curves_only = [flag for flag, given in (("--single", args.single),
                                            ("--speeds", args.speeds),
                                            ("--prominence", args.prominence is not None),
                                            ("--score", args.score != "own")) if given]
    if args.anyway and args.by != "motion":
        raise CliError("--anyway reports --by motion's movements where the library does "
                       "not fit; give --by motion with it")
    if args.by == "motion" and curves_only:
        raise CliError(f"{', '.join(curves_only)} set the distance curves' rule, which "
                       "--by motion does not read")
    per_library = {}
    for path in args.library:
        library, analysis = _analyse(args, read_library(path))
        if args.by == "motion":
            out = _detect_by_motion(args, analysis, library)
            per_library[str(path)] = out
            continue
        out = detect(analysis, library, args.keyframe, score=args.score, single=args.single,
                     speeds=_speeds(args.speeds), prominence=args.prominence)
        per_library[str(path)] = out
        print(f"{len(out['detections'])} detections of {out['keyframe']} ({path}): "
              + ", ".join(_detection(d) for d in out["detections"]))
        if not out["detections"] and out["rejected"]:
            print("  no key frame of the stroke agrees with this video's frames (another "
                  "person or view?): --by motion finds the stroke in the tracked joints' "
                  "motion instead")
        if out["rejected"]:
            print(f"  {len(out['rejected'])} more minima left out: the key frames do not agree "
                  "with the frames there (fewer than "
                  f"{FIT_PAIRS:.0f} agreeing points; frames "
                  + _frames(out["rejected"]) + ")")
    events = merge_events(per_library)
    result = dict(next(iter(per_library.values()))) if len(per_library) == 1 else {}
    result.update({"events": events, "libraries": per_library if len(per_library) > 1
                   else {k: {"keyframe": v["keyframe"]} for k, v in per_library.items()}})
    write_text_atomic(args.out, json.dumps(result))
    print(f"{len(events)} events -> {args.out}")
    return 0


def _frames(found: list[dict], most: int = 12) -> str:
    """The first ``most`` detections' frames, for a one-line summary."""
    return (", ".join(str(d["frame"]) for d in found[:most])
            + (" ..." if len(found) > most else ""))


def _detect_by_motion(args, analysis, library) -> dict:
    """``detect --by motion``: the video tracked (cached as ``track`` is), then the stroke
    read off the tracked joints (``detection.detect_by_motion``)."""
    from .analysis import track
    from .detection import detect_by_motion

    update, close = _stages(Path(args.video).name)
    try:
        result = track(analysis, library, workers=args.workers, progress=update,
                       config=_config(args))
    finally:
        close()
    try:
        out = detect_by_motion(analysis, library, result, args.keyframe, at=args.at,
                               anyway=args.anyway)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(f"{len(out['detections'])} detections of {out['keyframe']} by the motion towards "
          f"{out['next']} (at its {out['at']}): "
          + ", ".join(f"{d['frame']} (progress {d['progress']:.2f})"
                      for d in out["detections"]))
    unfit = [d for d in out["rejected"] if d.get("reason")]
    if unfit:
        print(f"  {len(unfit)} movements not reported: {unfit[0]['reason']} (frames "
              + _frames(unfit) + "; --anyway reports them)")
    smaller = [d for d in out["rejected"] if not d.get("reason")]
    if smaller:
        print(f"  {len(smaller)} smaller movements left out (frames " + _frames(smaller) + ")")
    if result.meta["fit"]["verdict"] != "fits":
        print("warning: " + result.meta["fit"]["message"])
    return out


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"needs a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"needs a finite number > 0, got {text!r}")
    return value


def _speeds(text: str | None):
    if not text:
        return None
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise CliError(f"--speeds takes SLOWEST:FASTEST, e.g. 0.3:3, got {text!r}") from None
    if not 0 < lo <= hi:
        raise CliError(f"--speeds needs 0 < SLOWEST <= FASTEST, got {text!r}")
    return lo, hi


def _detection(d: dict) -> str:
    if "speed" not in d:
        return str(d["frame"])
    return f"{d['frame']} (score {d['score']:.1f}, speed x{d['speed']:.2f})"


def _cmd_track(args) -> int:
    from .analysis import track
    from .io.library import read_library
    from .io.track import write_track

    library = read_library(args.library)
    options = {"markov": args.markov, "score": args.score, "level": args.localise,
               "config": _config(args), "fuse": not args.no_fuse, "place": not args.no_place}
    if args.preview is not None:
        return _preview(args, library, options)
    library, analysis = _analyse(args, library)
    update, close = _stages(Path(args.video).name)
    try:
        result = track(analysis, library, workers=args.workers, progress=update, **options)
    finally:
        close()
    write_track(args.out, result)
    conf = result.joints[:, :, 3]
    print(f"tracked {result.n_frames} frames -> {args.out} (mean joint confidence "
          f"{float(conf.mean()):.2f}; recomputed {len(analysis.recomputed)} key frames"
          + (f", joints of {len(analysis.retransferred)} transferred again"
             if analysis.retransferred else "") + ")")
    print(("warning: " if result.meta["fit"]["verdict"] != "fits" else "")
          + result.meta["fit"]["message"])
    return 0


def _preview(args, library, options) -> int:
    """``track --preview K``: every K-th frame tracked, the rest filled (kfstudio.preview)."""
    from .io.track import write_track
    from .io.video import open_video
    from .preview import preview_track

    library = _runnable(args, library)
    with open_video(args.video) as v:
        n = len(v)
    update, close = _stages(Path(args.video).name)
    try:
        result = preview_track(args.video, library, args.preview or None, workers=args.workers,
                               progress=update, user_boxes=_user_boxes(args, n),
                               analyse_options={"options": _options(args),
                                                "config": _config(args),
                                                "region": _region(args)},
                               track_options=options)
    finally:
        close()
    write_track(args.out, result)
    sampled, every = len(result.meta["preview"]["sampled"]), result.meta["preview"]["every"]
    print(f"preview: tracked {sampled} of {result.n_frames} frames (every {every}th), "
          f"the rest filled in -> {args.out}; run without --preview to match every frame")
    print(("warning: " if result.meta["fit"]["verdict"] != "fits" else "")
          + result.meta["fit"]["message"])
    return 0


def _cmd_render(args) -> int:
    from .io.track import read_track
    from .render import render_track

    track = read_track(args.track)
    update, close = _stages(Path(args.video).name)
    try:
        n = render_track(args.video, track, args.out, region=not args.no_region,
                         frame_number=not args.no_frame_number,
                         progress=lambda done, total: update("render", done, total))
    finally:
        close()
    print(f"rendered {n} frames with the skeleton -> {args.out}")
    return 0


def _cmd_export(args) -> int:
    from .io.export import export_track
    from .io.track import read_track

    track = read_track(args.track)
    w, h = track.meta.get("width"), track.meta.get("height")
    if not w or not h:
        from .io.video import open_video

        with open_video(track.video) as v:
            w, h = v.size
    try:
        export_track(track, args.format, args.out, w, h, frames_dir=args.frames)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(f"exported {track.n_frames} frames as {args.format} -> {args.out}"
          + (f" (the frames as images in {args.frames})" if args.frames else ""))
    return 0


def _cmd_matrix(args) -> int:
    from .detection import distance_matrix
    from .io.atomic import atomic_path
    from .io.library import read_library

    library = read_library(args.library)
    try:
        start, stop = (int(v) for v in args.frames.split(":"))
    except ValueError:
        raise CliError(f"--frames takes START:STOP, got {args.frames!r}") from None
    library, analysis = _analyse(args, library)
    if not 0 <= start < stop <= len(analysis.boxes):
        raise CliError(f"--frames {args.frames} is outside 0:{len(analysis.boxes)}")
    m = distance_matrix(args.video, analysis, library, range(start, stop), against=args.against,
                        half=args.half, options=_options(args), score=args.score)
    with atomic_path(args.out, suffix=".npy") as tmp:
        np.save(tmp, m)
    print(f"distance matrix {m.shape[0]} x {m.shape[1]} ({args.against}) -> {args.out}")
    return 0


def _cmd_batch(args) -> int:
    from .batch import run_batch
    from .io.library import read_library

    if not read_library(args.library).keyframes:
        raise CliError(f"{args.library}: the library has no key frames (make them in the "
                       "studio, or with kfstudio library make)")

    done = run_batch(args.folder, args.library, args.out, _options(args), workers=args.workers,
                     scheduler=args.scheduler, level=args.localise, config=_config(args),
                     boxes_dir=args.boxes, region=_region(args), fuse=not args.no_fuse,
                     cache_dir=_cache(args), stages=_stages, say=print,
                     place=not args.no_place)
    print(f"{len(done)} videos done -> {args.out}")
    from .io.track import read_track

    unfit = []
    for path in done:  # how the library fits each video, said where it does not
        fit = read_track(path).meta.get("fit") or {}
        if fit.get("verdict", "fits") != "fits":
            unfit.append(path)
            print(f"warning: {Path(path).stem}: {fit['message']}")
    if unfit:
        print(f"the library does not fully fit {len(unfit)} of {len(done)} videos: their "
              "skeletons are guesses where it does not (see the warnings above)")
    return 0


def _cmd_learn(args) -> int:
    from .io.params import write_params
    from .learning import learn_params

    penn = []
    if args.penn:
        from .io.shared import DataMissing, penn_ids

        try:
            penn = penn_ids("tennis_forehand")[: args.penn]
        except DataMissing as exc:
            raise CliError(f"--penn: {exc}") from None
    try:
        cfg, learnt = learn_params(args.folders, penn, _config(args), workers=args.workers,
                                   progress=print)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    write_params(args.out, cfg, learnt)
    print(f"gamma {cfg.gamma} (x box height), rho {cfg.rho}")
    for name in cfg.link_sigma:
        print(f"  {name:11s} sigma {cfg.link_sigma[name]:.3f} (x length)  delta "
              f"{cfg.link_delta[name]:.3f} rad  ({learnt['links'][name]} links)")
    print(f"-> {args.out} (use with kfstudio track --params {args.out})")
    return 0


def _cmd_eval(args) -> int:
    from .evaluation import evaluate

    if args.workers < 1:
        raise CliError(f"--workers must be at least 1, got {args.workers}")
    import time

    t0 = time.perf_counter()
    evaluate(Path(args.out), quick=args.quick, workers=args.workers,
             log=lambda msg: print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True))
    return 0


def add_pipeline_commands(sub) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    lib = sub.add_parser("library", help="inspect or make key-frame libraries (.kfl)")
    lsub = lib.add_subparsers(dest="library_command", metavar="ACTION", required=True)
    info = lsub.add_parser("info", help="list a library's key frames")
    info.add_argument("library")
    info.set_defaults(func=_cmd_library_info)
    make = lsub.add_parser(
        "make", help="make a library from a video with known joints (truth.json)",
        formatter_class=fmt,
        epilog="example:\n  kfstudio library make sample_data/forehand/video.mp4 --truth "
               "sample_data/forehand/truth.json \\\n    --masks sample_data/forehand/masks.npz "
               "--keyframe forehand_start:38:upper --out lib.kfl")
    make.add_argument("video")
    make.add_argument("--truth", required=True,
                      help="the joints: truth.json, or COCO keypoints JSON, CVAT XML, "
                           "DeepLabCut CSV, an OpenPose JSON folder")
    make.add_argument("--skeleton", default=None,
                      help="your own skeleton (kfstudio-skeleton JSON; default the person)")
    make.add_argument("--joint-map", default=None, metavar="JOINT=NAME,...",
                      help="skeleton joint = the file's joint, where names differ "
                           "(e.g. head=nose); other names are matched as they are")
    make.add_argument("--masks", help="masks.npz: keep only edges on the person")
    make.add_argument("--keyframe", action="append", required=True, metavar="NAME:FRAME:HALF",
                      help="a key frame (half: upper, lower or whole); repeat, in stroke order")
    make.add_argument("--out", required=True, type=output_file)
    make.set_defaults(func=_cmd_library_make)
    merge = lsub.add_parser(
        "merge", help="one library of several (e.g. several people's key frames of a phase)",
        formatter_class=fmt,
        epilog="example:\n  kfstudio library merge golfer_a.kfl golfer_b.kfl --out golf.kfl\n"
               "A name already taken gets its source video's name appended; every frame is "
               "matched to every key frame and takes the best of each half.")
    merge.add_argument("libraries", nargs="+", metavar="LIBRARY")
    merge.add_argument("--out", required=True, type=output_file)
    merge.set_defaults(func=_cmd_library_merge)
    adapt = lsub.add_parser(
        "adapt", help="make another person's library this video's: its key frames re-made at "
                      "the frames that look most like them, with the tracked joints",
        formatter_class=fmt,
        epilog="example:\n  kfstudio library adapt swing2.mp4 --library golfer1.kfl --out "
               "swing2.kfl\nThe joints are the first pass's: check and correct them in the "
               "studio, then track with the adapted library (docs/cross-person.md).")
    adapt.add_argument("video")
    adapt.add_argument("--library", required=True, help="the library made on another video")
    adapt.add_argument("--out", required=True, type=output_file)
    _add_run_options(adapt)
    adapt.set_defaults(func=_cmd_library_adapt)

    det = sub.add_parser(
        "detect", help="find the action: minima of the key frames' distance curves",
        formatter_class=fmt,
        epilog="example:\n  kfstudio detect sample_data/forehand/video.mp4 --library "
               "sample_data/forehand/library.kfl --out det.json")
    det.add_argument("video")
    det.add_argument("--library", required=True, action="append",
                     help="key-frame library; repeat it (forehand, backhand, serve ...) for "
                          "one labelled event list")
    det.add_argument("--keyframe", help="the key frame that starts the stroke (default: first)")
    det.add_argument("--speeds", metavar="SLOWEST:FASTEST",
                     help="search the stroke's speed against the key frames', e.g. 0.3:3 "
                          "for slow motion (default: their speed, 15%% slack)")
    det.add_argument("--score", default="own", choices=["own", "residual", "combined"],
                     help="own: the matcher's own cost (default); residual: translation "
                          "residual; combined: both, normalised")
    det.add_argument("--prominence", type=_positive_float, default=None,
                     help="how far a detection's minimum must stand out, x the score's "
                          "spread (default 0.6; 1.5 suits strokes among long rest, as in "
                          "tennis, and loses back-to-back cycles)")
    det.add_argument("--single", action="store_true",
                     help="minima of that key frame's curve alone (the paper's rule)")
    det.add_argument("--by", default="match", choices=["match", "motion"],
                     help="match: minima of the key frames' distance curves (default); "
                          "motion: track the video and find each movement of the skeleton "
                          "from the key frame's pose towards the stroke's next key frame's "
                          "(for a library made on another person, whose key frames' edges "
                          "do not recur in this video)")
    det.add_argument("--at", default="onset", choices=["onset", "peak", "end"],
                     help="with --by motion: report a movement at its onset (a phase that "
                          "starts from rest, e.g. the top of a golf backswing; default), "
                          "at its fastest frame (a tennis contact) or at its end, where the "
                          "pose reaches the next key frame's (a golf impact)")
    det.add_argument("--anyway", action="store_true",
                     help="with --by motion: report the movements even where the library "
                          "does not fit the video (its skeleton there is a guess)")
    det.add_argument("--out", required=True, type=output_file)
    _add_run_options(det)
    det.set_defaults(func=_cmd_detect)

    trk = sub.add_parser("track", help="track the joints through a video", formatter_class=fmt,
                         epilog="example:\n  kfstudio track clip.mp4 --library lib.kfl "
                                "--out clip.kft --workers 2")
    trk.add_argument("video")
    trk.add_argument("--library", required=True)
    trk.add_argument("--out", required=True, type=output_file, help="track file (.kft)")
    trk.add_argument("--score", default="residual", choices=["residual", "own", "combined"],
                     help="score that chooses the key frame (default residual)")
    trk.add_argument("--markov", action="store_true",
                     help="choose key frames by a Markov chain over them (Viterbi) instead of "
                          "the lowest distance per frame (measured slightly better on the sample)")
    trk.add_argument("--preview", type=positive_int, nargs="?", const=0,
                     default=None, metavar="K",
                     help="a first pass in seconds: track every K-th frame (default: about "
                          f"{PREVIEW_FRAMES} frames of the video, at least every "
                          f"{PREVIEW_EVERY}th) and fill the frames between (no cache)")
    _add_run_options(trk)
    trk.set_defaults(func=_cmd_track)

    exp = sub.add_parser("export", help="export a track to COCO keypoints, CVAT XML, CSV, "
                                        "DeepLabCut's CSV, SLEAP .slp, NWB or Label Studio")
    exp.add_argument("track")
    exp.add_argument("--format", required=True, choices=list(EXPORT_FORMATS),
                     help="slp, nwb and labelstudio are written by sleap-io (the formats "
                          "extra) and reference the track's video")
    exp.add_argument("--frames", default=None, metavar="DIR",
                     help="coco: also write the video's frames as the images the JSON names "
                          "(for readers that open them, e.g. sleap-io's load_coco with "
                          "dataset_root=DIR)")
    exp.add_argument("--out", required=True, type=output_file)
    exp.set_defaults(func=_cmd_export)

    ren = sub.add_parser(
        "render", help="a video with the track's skeleton drawn on it (mp4)",
        formatter_class=fmt,
        epilog="example:\n  kfstudio render clip.mp4 --track clip.kft --out overlay.mp4\n"
               "Joints by provenance (green key frame, yellow to red matched by confidence, "
               "blue corrected, violet imported), at the video's frame rate and size.")
    ren.add_argument("video")
    ren.add_argument("--track", required=True, help="track file (.kft) of this video")
    ren.add_argument("--out", required=True, type=output_file, help="video to write (.mp4)")
    ren.add_argument("--no-region", action="store_true", help="leave out the region's box")
    ren.add_argument("--no-frame-number", action="store_true",
                     help="leave out the frame number")
    ren.set_defaults(func=_cmd_render)

    imp = sub.add_parser(
        "import", formatter_class=fmt,
        help="import labels or predictions (COCO, CVAT, DeepLabCut, OpenPose, SLEAP, NWB, "
             "Label Studio, Ultralytics) as a track",
        epilog="example:\n  kfstudio import CollectedData_me.csv --video clip.mp4 --out "
               "clip.kft\n  kfstudio studio clip.mp4 --track clip.kft   # review, correct")
    imp.add_argument("poses", help="COCO keypoints .json, CVAT for video 1.1 .xml, "
                                   "DeepLabCut .csv / .h5 / project folder, a folder of "
                                   "OpenPose .json, SLEAP .slp, NWB .nwb, Label Studio .json, "
                                   "an Ultralytics dataset (data.yaml)")
    imp.add_argument("--video", required=True, help="the video the poses belong to")
    imp.add_argument("--out", required=True, type=output_file, help="track file (.kft)")
    imp.add_argument("--format", default="auto", choices=["auto", *ALL_FORMATS],
                     help="default: from the name, else the content")
    imp.add_argument("--track-name", default=None,
                     help="the person to read from a file of several tracks (SLEAP, NWB)")
    imp.add_argument("--instance", type=count, default=None,
                     help="else the k-th instance of each frame (0 the first)")
    imp.add_argument("--skeleton", default=None, help="kfstudio-skeleton JSON (default person)")
    imp.add_argument("--library", default=None, help="take the skeleton from this library")
    imp.add_argument("--joint-map", default=None, metavar="JOINT=NAME,...",
                     help="skeleton joint = the file's joint, where names differ")
    imp.add_argument("--openpose-model", default="body25",
                     choices=["body25", "body25b", "coco18"])
    imp.set_defaults(func=_cmd_import)

    mat = sub.add_parser("matrix", help="distance matrix of a frame range (the paper's fig. 4-6)")
    mat.add_argument("video")
    mat.add_argument("--library", required=True, help="key-frame library (.kfl)")
    mat.add_argument("--frames", required=True, metavar="START:STOP",
                     help="the frames of the video to compare (STOP not included)")
    mat.add_argument("--against", default="self", choices=["self", "keyframes"],
                     help="self: every frame against every frame of the range (the paper's "
                          "figure); keyframes: every frame against the library's key frames")
    mat.add_argument("--half", default="upper", choices=["upper", "lower", "whole"],
                     help="the body half whose edges are matched (default upper)")
    mat.add_argument("--score", default="residual", choices=["residual", "own", "combined"],
                     help="residual: the translation residual (the paper's distance); own: "
                          "the matcher's own cost; combined: both")
    mat.add_argument("--out", required=True, type=output_file, help=".npy file")
    _add_run_options(mat)
    mat.set_defaults(func=_cmd_matrix)

    lrn = sub.add_parser(
        "learn", formatter_class=fmt,
        help="learn the chain prior's and observations' parameters from ground truth",
        epilog="example:\n  kfstudio learn sample_data/forehand --penn 40 --out params.json")
    lrn.add_argument("folders", nargs="*",
                     help="ground-truth folders (video.mp4, truth.json, masks.npz and "
                          "library.kfl, or key frames at four phases of the stroke)")
    lrn.add_argument("--penn", type=count, default=0,
                     help="also learn the links from this many Penn Action forehands")
    lrn.add_argument("--params", default=None, help="start from these parameters")
    lrn.add_argument("--workers", type=positive_int, default=2)
    lrn.add_argument("--out", required=True, type=output_file, help="parameter file (.json)")
    lrn.set_defaults(func=_cmd_learn)

    bat = sub.add_parser("batch", help="track every video in a folder (skips finished ones)")
    bat.add_argument("folder")
    bat.add_argument("--library", required=True)
    bat.add_argument("--out", required=True)
    bat.add_argument("--scheduler", default=None,
                     help="Dask scheduler address (needs the [distributed] extra)")
    _add_run_options(bat)
    bat.set_defaults(func=_cmd_batch)

    ev = sub.add_parser(
        "eval", formatter_class=fmt,
        help="accuracy report: kfstudio against baselines on ground truth and real data",
        description="Recognition P/R/F1 and tracking PCK/pixel errors of kfstudio (each "
                    "localisation level, shape context in place of order structure) and of "
                    "open-loop transfer, Lucas-Kanade and key-frame copy, with fixed seeds. "
                    "Writes results.json, report.md and PNG plots. Parts that need the "
                    "shared data folder are skipped (and said so) when it is absent.",
        epilog="examples:\n  kfstudio eval --quick --out eval-quick    # about 3 min on 2 cores"
               "\n  kfstudio eval --out docs/results            # the full report")
    ev.add_argument("--quick", action="store_true",
                    help="shorter sequences and fewer cases (a few minutes)")
    ev.add_argument("--out", default="eval-results", help="output folder (default eval-results)")
    ev.add_argument("--workers", type=positive_int, default=2,
                    help="matcher processes (default 2)")
    ev.set_defaults(func=_cmd_eval)
