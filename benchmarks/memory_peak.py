"""Peak memory of detect and track (the main process and its workers together), for a
30-frame 3840x2160 render and the 480x360 sample cut to 30 frames; with ``--long N``, of
track on the sample played forwards and back to N frames against its first 750, with and
without the results cache (memory flat in the video's length: the ratios should stay near
1).

    .venv/bin/python benchmarks/memory_peak.py [--workers 2] [--long 20000]

Each command runs in a subprocess whose process tree's resident memory is summed every
0.1 s (ps); the baseline in the same run is importing kfstudio alone. Target (the speed
issue): under 1 GB for any input.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
KFSTUDIO = [sys.executable, "-m", "kfstudio.cli"]


def tree_rss(pid: int) -> int:
    out = subprocess.run(["ps", "-eo", "pid,ppid,rss"], capture_output=True, text=True).stdout
    kids: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    for line in out.splitlines()[1:]:
        p, pp, r = (int(v) for v in line.split())
        kids.setdefault(pp, []).append(p)
        rss[p] = r
    total, stack = 0, [pid]
    while stack:
        p = stack.pop()
        total += rss.get(p, 0)
        stack += kids.get(p, [])
    return total * 1024


def peak(cmd: list[str]) -> tuple[float, int]:
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    top = 0
    while proc.poll() is None:
        top = max(top, tree_rss(proc.pid))
        time.sleep(0.1)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed with status {proc.returncode}")
    return top / 2**20, proc.returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", default="2")
    parser.add_argument("--long", type=int, default=0, metavar="N",
                        help="also track an N-frame video (the sample played forwards and "
                             "back), with and without the cache; 20000 frames take about "
                             "an hour on 2 cores")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        subprocess.run(KFSTUDIO + ["synth", "--out", str(tmp / "k4"), "--seconds", "1.2",
                                   "--size", "3840x2160", "--seed", "3"], check=True,
                       stdout=subprocess.DEVNULL)
        from kfstudio.evaluation.cases import trimmed

        small, _ = trimmed(SAMPLE, tmp / "small", 30)
        base, _ = peak([sys.executable, "-c", "import kfstudio.analysis, kfstudio.cli"])
        print(f"importing kfstudio: {base:.0f} MB")
        lib = str(SAMPLE / "library.kfl")
        for label, video in (("3840x2160, 30 frames", tmp / "k4" / "video.mp4"),
                             ("480x360, 30 frames", small)):
            for cmd in ("detect", "track"):
                mb, _ = peak(KFSTUDIO + [cmd, str(video), "--library", lib, "--out",
                                         str(tmp / f"out-{cmd}"), "--no-cache",
                                         "--workers", args.workers])
                print(f"{cmd:6s} {label}: peak {mb:.0f} MB (x{mb / base:.1f} the imports)")
        if args.long:
            long_rows(tmp, lib, args.long, args.workers)


def long_rows(tmp: Path, lib: str, n: int, workers: str) -> None:
    """track on 750 frames and on ``n`` frames of the sample played forwards and back."""
    from kfstudio.io.video import open_video, write_video

    with open_video(SAMPLE / "video.mp4") as video:
        fps, size, clip = video.fps, video.size, list(video)
    m = len(clip)

    def frames(count):
        for t in range(count):
            k = t % (2 * m - 2)
            yield clip[k if k < m else 2 * m - 2 - k]

    for count in (750, n):
        write_video(tmp / f"long{count}.mp4", frames(count), fps, size)
    rows = {}
    for count in (750, n):
        for cache in (["--no-cache"], ["--cache", str(tmp / f"cache{count}")]):
            start = time.monotonic()
            rows[count, cache[0]], _ = peak(
                KFSTUDIO + ["track", str(tmp / f"long{count}.mp4"), "--library", lib, "--out",
                            str(tmp / "out-long"), "--workers", workers, *cache])
            print(f"track  {size[0]}x{size[1]}, {count} frames, {cache[0]}: peak "
                  f"{rows[count, cache[0]]:.0f} MB ({time.monotonic() - start:.0f} s)",
                  flush=True)
    for cache in ("--no-cache", "--cache"):
        print(f"peak ratio {n} frames / 750 frames ({cache}) = "
              f"{rows[n, cache] / rows[750, cache]:.2f}")


if __name__ == "__main__":
    main()
