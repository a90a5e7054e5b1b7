"""The long fuzz run over every loader, and the bomb figures.

    .venv/bin/python benchmarks/fuzz_loaders.py [--cases 10000] [--seed 0]

For each loader (library, track, truth, masks, params, boxes, project, skeleton, COCO, CVAT,
DeepLabCut, OpenPose and, with sleap-io, SLEAP) it feeds ``--cases``
mutated inputs (byte, zip, array-header and JSON-value mutations of valid files; see
tests/fuzzing.py) and prints how many ended in an exception other than the format's own
error (target 0), with the most common ones. Then a 2 GiB zip bomb (honest and lying
headers) is given to read_library, read_track and the studio's upload path, printing the
time and the peak of traced memory for each (targets: under 1 s, under 100 MB).
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
import tracemalloc
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.fuzzing import FIXTURE, fuzz, loaders, write_bomb

GiB = 1 << 30


def measure(fn) -> tuple[float, float, str]:
    tracemalloc.start()
    t = time.perf_counter()
    try:
        fn()
        outcome = "ACCEPTED"
    except Exception as exc:
        outcome = f"{type(exc).__name__}: {str(exc)[-70:]}"
    dt = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return dt, peak, outcome


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", nargs="*", default=None, metavar="LOADER",
                    help="fuzz only these loaders (\"bombs\": the bombs; without it skipped)")
    args = ap.parse_args()
    import cv2

    # OpenCV's complaints about broken crops are expected here
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    from kfstudio.io.library import read_library
    from kfstudio.io.track import read_track
    from kfstudio.studio.session import Session

    total = 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        everything = loaders(tmp / "seeds")
        slowest_all = 0.0
        for loader in everything:
            if args.only and loader.name not in args.only:
                continue
            t = time.perf_counter()
            seconds: list[float] = []
            bad = fuzz(loader, args.cases, tmp, args.seed, seconds)
            total += sum(bad.values())
            slowest_all = max(slowest_all, max(seconds, default=0.0))
            print(f"{loader.name:8s} {args.cases} inputs: {sum(bad.values())} unexpected "
                  f"exceptions ({time.perf_counter() - t:.0f} s; slowest input "
                  f"{max(seconds, default=0.0):.2f} s; peak RSS so far "
                  f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB)",
                  flush=True)
            for problem, n in bad.most_common(5):
                print(f"           {n} x {problem}")
        if not args.only or "bombs" in args.only:
            with zipfile.ZipFile(FIXTURE) as zf:
                members = {i.filename: zf.read(i) for i in zf.infolist()
                           if i.filename != "manifest.json"}
            session = Session(tmp / "clip.mp4", tmp / "project")
            for declare, label in ((None, "honest"), (1000, "lying")):
                bomb = tmp / f"bomb-{label}.kfl"
                write_bomb(bomb, members, "manifest.json", 2 * GiB, declare)
                data = bomb.read_bytes()
                for what, fn in (("read_library", lambda b=bomb: read_library(b)),
                                 ("studio upload", lambda d=data: session.import_library(d))):
                    dt, peak, outcome = measure(fn)
                    print(f"2 GiB bomb ({label} header, {len(data) >> 20} MB file), {what}: "
                          f"{dt * 1000:.0f} ms, peak {peak:.1f} MB traced; {outcome}")
            left = sorted(p.name for p in (tmp / "project" / "imported").iterdir())
            print(f"files kept from rejected uploads: {len(left)}")
            session.close()
            track_bomb = tmp / "bomb.kft"
            seed = tmp / "seed.kft"
            seed.write_bytes(next(L for L in everything if L.name == "track").seeds[0])
            with zipfile.ZipFile(seed) as zf:
                meta = zf.read("track.json")
            write_bomb(track_bomb, {"track.json": meta}, "arrays.npz", 2 * GiB)
            dt, peak, outcome = measure(lambda: read_track(track_bomb))
            print(f"2 GiB bomb in a track, read_track: {dt * 1000:.0f} ms, peak {peak:.1f} MB; "
                  f"{outcome}")
    print(f"unexpected exceptions in all: {total}; slowest input {slowest_all:.2f} s "
          f"(target under 10 s); peak RSS of the whole run "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB (target: no "
          "input under 10 MB over 500 MB)")
    return 0 if total == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
