"""The kfstudio command line: parses arguments, calls io and track, prints progress."""

from __future__ import annotations

import argparse
import sys

from . import __version__
from .cli_common import (
    CliError,
    count,
    non_negative_float,
    port,
    positive_float,
    positive_int,
    report_crash,
)

EPILOG = """examples:
  kfstudio demo                                        open the studio on the shipped sample
  kfstudio synth --out clip --seconds 10 --seed 3      render a sequence with exact joints
  kfstudio library info sample_data/forehand/library.kfl
  kfstudio detect clip/video.mp4 --library LIB --out det.json
  kfstudio track clip/video.mp4 --library LIB --out clip/track.kft
  kfstudio export clip/track.kft --format coco --out clip/track.json
  kfstudio batch videos/ --library LIB --out results/
"""


def _cmd_demo(args: argparse.Namespace) -> int:
    from .studio.serve import SAMPLE, serve_forever

    if not (SAMPLE / "video.mp4").exists():
        raise CliError(f"the sample is missing: {SAMPLE}/video.mp4")
    return serve_forever([str(SAMPLE / "video.mp4")], library=str(SAMPLE / "library.kfl"),
                         project=args.project, host=args.host, port=args.port,
                         workers=args.workers, level=args.localise, token=not args.no_token)


def _cmd_studio(args: argparse.Namespace) -> int:
    from .studio.serve import serve_forever

    if not args.videos:
        raise CliError("give at least one video to open (or run kfstudio demo)")
    return serve_forever(args.videos, library=args.library, project=args.project,
                         host=args.host, port=args.port, workers=args.workers,
                         level=args.localise, track=args.track, token=not args.no_token)


def _add_server_options(p) -> None:
    from .track.config import LEVELS

    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=port, default=8080, help="port (the next free one if busy)")
    from .cli_pipeline import add_cache_max

    add_cache_max(p)
    p.add_argument("--no-token", action="store_true",
                   help="serve without the per-run access token in the URL (any program on "
                        "this machine, or on the network with --host, can then drive it)")
    p.add_argument("--project", default=None,
                   help="project folder for autosave (default: the per-user data folder, "
                        "~/.local/share/kfstudio/projects/ on Linux)")
    p.add_argument("--workers", type=positive_int, default=2,
                   help="matcher processes (default 2)")
    p.add_argument("--localise", default="full", choices=list(LEVELS),
                   help="joint localisation level (default full)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kfstudio",
        description="Recognise and track human actions in video from a few key frames.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"kfstudio {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo = sub.add_parser("demo", help="open the studio on the shipped sample")
    _add_server_options(demo)
    demo.set_defaults(func=_cmd_demo)
    studio = sub.add_parser(
        "studio", help="open the studio: annotate key frames, match, review, correct, export",
        epilog="example:\n  kfstudio studio clip.mp4 --library lib.kfl --port 8080",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    studio.add_argument("videos", nargs="*", metavar="VIDEO")
    studio.add_argument("--library", default=None, help="key-frame library to start from")
    studio.add_argument("--track", default=None,
                        help="a track to review and correct (kfstudio import makes one from "
                             "COCO, CVAT, DeepLabCut or OpenPose files)")
    _add_server_options(studio)
    studio.set_defaults(func=_cmd_studio)
    synth = sub.add_parser(
        "synth", help="render a sequence with exact joints (video.mp4, truth.json, masks.npz)",
        description="Render a tennis player with exact ground truth; deterministic for a seed.",
        epilog="example:\n  kfstudio synth --out clip --seconds 12 --seed 7 --strokes F,F,B,F",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    synth.add_argument("--out", required=True, help="output folder")
    synth.add_argument("--seconds", type=positive_float, default=10.0)
    synth.add_argument("--slow", type=positive_float, default=1.0,
                       help="slow motion: 0.3 plays the motion at 0.3x speed (default 1)")
    synth.add_argument("--seed", type=count, default=0)
    synth.add_argument("--motion", default="procedural",
                       help="procedural, or penn:ID for a Penn Action stroke (a tennis "
                            "player with a racket, or for ids 789-954 a golfer with a club), "
                            "penn:ID+ID+... for several in a row (needs shared data)")
    synth.add_argument("--size", default="480x360", help="WxH in px")
    synth.add_argument("--strokes", default=None,
                       help="procedural strokes in order, F (forehand), B (backhand), S (serve), "
                       "e.g. F,B,S")
    synth.add_argument("--pan", type=non_negative_float, default=30.0,
                       help="camera pan amplitude, px")
    synth.add_argument("--jitter", type=non_negative_float, default=0.5,
                       help="camera shake, px")
    synth.add_argument("--noise", type=non_negative_float, default=3.0,
                       help="sensor noise, grey levels")
    synth.set_defaults(func=_cmd_synth)
    from .cli_pipeline import add_cache_max, add_pipeline_commands

    add_pipeline_commands(sub)
    cache = sub.add_parser("cache", help="what the results cache holds, or empty it",
                           epilog="examples:\n  kfstudio cache info\n  kfstudio cache clear",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    cache.add_argument("action", choices=["info", "clear"])
    cache.add_argument("--cache", default=None,
                       help="cache folder (default: the per-user cache, "
                            "~/.cache/kfstudio/results on Linux)")
    add_cache_max(cache)
    cache.set_defaults(func=_cmd_cache)
    return parser


def _cmd_cache(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .io.cache import cache_info, clear_cache, describe_size, results_cache_dir

    root = Path(args.cache) if args.cache else results_cache_dir()
    if args.cache and root.exists() and not root.is_dir():
        raise CliError(f"--cache {root} is not a folder")
    if args.action == "clear":
        files, freed = clear_cache(root)
        print(f"removed {files} entries ({describe_size(freed)}) from {root}")
        return 0
    info = cache_info(root)
    videos = f"{info['videos']} video{'' if info['videos'] == 1 else 's'}"
    kept = (f" ({describe_size(info['histogram_bytes'])} of them the studio's frame "
            "histograms, which a key frame added there is matched from)"
            if info["histogram_bytes"] else "")
    print(f"{root}: {info['entries']} entries for {videos}, "
          f"{describe_size(info['bytes'])} of a cap of {describe_size(info['cap'])}{kept}")
    return 0


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CliError(f"--size must look like 480x360, got {text!r}") from None
    if w < 64 or h < 64:
        raise CliError(f"--size must be at least 64x64, got {text!r}")
    return w, h


def _cmd_synth(args: argparse.Namespace) -> int:
    from .io.shared import DataMissing
    from .synth.sequence import make_sequence

    strokes = None
    if args.strokes:
        names = {"F": "forehand", "B": "backhand", "S": "serve"}
        try:
            strokes = [names[s.strip().upper()] for s in args.strokes.split(",")]
        except KeyError:
            raise CliError(f"--strokes takes F, B and S separated by commas, got "
                           f"{args.strokes!r}") from None
    try:
        truth = make_sequence(args.out, seconds=args.seconds, seed=args.seed,
                              motion=args.motion, size=_parse_size(args.size), strokes=strokes,
                              pan=args.pan, jitter=args.jitter, noise=args.noise,
                              slow=args.slow)
    except DataMissing as exc:
        raise CliError(f"--motion {args.motion}: {exc}") from None
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(f"wrote {truth.n_frames} frames and {len(truth.events)} events to {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    from .io.boxes import BoxesFormatError
    from .io.cache import CacheSettingError, evicted, eviction_note, set_cache_max
    from .io.library import LibraryFormatError
    from .io.params import ParamsFormatError
    from .io.poses import PosesFormatError
    from .io.skeleton import SkeletonFormatError
    from .io.track import TrackFormatError
    from .io.truth import TruthFormatError
    from .io.video import VideoError
    from .studio.session import ProjectFormatError

    set_cache_max(getattr(args, "cache_max", None))  # None: KFSTUDIO_CACHE_MAX or 2 GB
    before = evicted()
    try:
        code = int(args.func(args) or 0)
        note = eviction_note(before)
        if note:
            print(note, file=sys.stderr)
        return code
    except (CliError, VideoError, LibraryFormatError, TrackFormatError, TruthFormatError,
            ParamsFormatError, BoxesFormatError, ProjectFormatError, PosesFormatError,
            SkeletonFormatError, CacheSettingError,
            KeyError, FileNotFoundError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"kfstudio {args.command}: error: {message}", file=sys.stderr)
        return 2
    except OSError as exc:  # the disk or a path the checks could not foresee: one line
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"kfstudio {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"kfstudio {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug or the machine: one line here, the traceback in a log
        log = report_crash(args.command, exc)
        where = f"; the details are in {log}" if log else ""
        print(f"kfstudio {args.command}: unexpected error: {type(exc).__name__}: {exc}{where}",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
