"""Track every video of a folder: on this machine, or as jobs on a Dask cluster."""

from __future__ import annotations

from pathlib import Path

from .io.video import VIDEO_SUFFIXES


def videos_in(folder) -> list[Path]:
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder")
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)


def boxes_for(video: Path, boxes_dir) -> Path | None:
    """The boxes file of a video in ``boxes_dir`` (VIDEO_STEM.csv or .json), if any."""
    if boxes_dir is None:
        return None
    for suffix in (".csv", ".json"):
        p = Path(boxes_dir) / f"{video.stem}{suffix}"
        if p.exists():
            return p
    return None


def track_one(video: str, library_path: str, out: str, options, workers: int = 1,
              level: str = "full", config=None, boxes: str | None = None, region=None,
              fuse: bool = True, cache_dir=None, stages=None, place: bool = True) -> str:
    """Analyse and track one video, writing ``out`` (a .kft track); returns ``out``.
    ``stages(name)`` gives (update, close) for per-stage progress (the CLI's bars)."""
    from .analysis import analyse, track
    from .io.boxes import read_boxes
    from .io.library import read_library
    from .io.track import write_track

    library = read_library(library_path)
    update, close = stages(Path(video).name) if stages else (None, lambda: None)
    try:
        analysis = analyse(video, library, options, workers=workers, cache_dir=cache_dir,
                           config=config, user_boxes=read_boxes(boxes) if boxes else None,
                           region=region, progress=update)
        result = track(analysis, library, level=level, config=config, fuse=fuse,
                       workers=workers, progress=update, place=place)
    finally:
        close()
    write_track(out, result)
    return out


def run_batch(folder, library_path, out_dir, options, *, workers: int = 2,
              scheduler: str | None = None, level: str = "full", config=None,
              boxes_dir=None, region=None, fuse: bool = True, cache_dir=None, stages=None,
              say=None, place: bool = True) -> list[str]:
    """Track the videos of ``folder`` whose track is not yet in ``out_dir``; a video's boxes
    (``boxes_for``) anchor its region when ``boxes_dir`` holds them. ``cache_dir``: where
    results are cached (never ``out_dir`` unless it is given so); ``stages``: per-stage
    progress (see track_one); ``say(line)`` hears which videos were skipped.

    Locally the videos run one after another, each with a process pool of ``workers``
    across its frames; with ``scheduler`` (a Dask address) every video is one job.
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    every = [(v, out_dir / f"{v.stem}.kft") for v in videos_in(folder)]
    todo = [(v, o) for v, o in every if not o.exists()]  # finished ones are skipped
    skipped = [v.name for v, o in every if o.exists()]
    if say and skipped:
        say(f"skipped {len(skipped)} videos already tracked in {out_dir}: "
            + ", ".join(skipped[:10]) + (" ..." if len(skipped) > 10 else ""))
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise RuntimeError("--scheduler needs the [distributed] extra: "
                               "pip install 'kfstudio[distributed]'") from None
        with Client(scheduler) as client:
            futures = [client.submit(track_one, str(v), str(library_path), str(o), options,
                                     1, level, config, _str(boxes_for(v, boxes_dir)), region,
                                     fuse, _str(cache_dir), None, place, pure=False)
                       for v, o in todo]
            return [f.result() for f in tqdm(futures, desc="videos", unit="video")]
    done = []
    for v, o in tqdm(todo, desc="videos", unit="video"):
        done.append(track_one(str(v), str(library_path), str(o), options, workers, level,
                              config, _str(boxes_for(v, boxes_dir)), region, fuse,
                              cache_dir, stages, place))
    return done


def _str(p: Path | None) -> str | None:
    return None if p is None else str(p)
