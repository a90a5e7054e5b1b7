"""Track every video of a folder: on this machine, or as jobs on a Dask cluster."""

from __future__ import annotations

from pathlib import Path

from .io.video import VIDEO_SUFFIXES


def videos_in(folder) -> list[Path]:
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder")
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)


def track_one(video: str, library_path: str, out: str, options, workers: int = 1,
              level: str = "full", config=None) -> str:
    """Analyse and track one video, writing ``out`` (a .kft track); returns ``out``."""
    from .analysis import analyse, track
    from .io.library import read_library
    from .io.track import write_track

    library = read_library(library_path)
    analysis = analyse(video, library, options, workers=workers,
                       cache_dir=Path(out).parent / ".kfstudio-cache", config=config)
    write_track(out, track(analysis, library, level=level, config=config))
    return out


def run_batch(folder, library_path, out_dir, options, *, workers: int = 2,
              scheduler: str | None = None, level: str = "full", config=None) -> list[str]:
    """Track the videos of ``folder`` whose track is not yet in ``out_dir``.

    Locally the videos run one after another, each with a process pool of ``workers``
    across its frames; with ``scheduler`` (a Dask address) every video is one job.
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = [(v, out_dir / f"{v.stem}.kft") for v in videos_in(folder)]
    todo = [(v, o) for v, o in todo if not o.exists()]  # finished ones are skipped
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise RuntimeError("--scheduler needs the [distributed] extra: "
                               "pip install 'kfstudio[distributed]'") from None
        with Client(scheduler) as client:
            futures = [client.submit(track_one, str(v), str(library_path), str(o), options,
                                     1, level, config, pure=False) for v, o in todo]
            return [f.result() for f in tqdm(futures, desc="videos", unit="video")]
    done = []
    for v, o in tqdm(todo, desc="videos", unit="video"):
        done.append(track_one(str(v), str(library_path), str(o), options, workers, level,
                              config))
    return done
