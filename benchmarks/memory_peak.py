"""Peak memory of detect and track (the main process and its workers together), for a
30-frame 3840x2160 render and the 480x360 sample cut to 30 frames.

    .venv/bin/python benchmarks/memory_peak.py [--workers 2]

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


if __name__ == "__main__":
    main()
