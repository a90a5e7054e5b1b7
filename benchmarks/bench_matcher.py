"""Matcher speed, memory and correspondence accuracy, as ratios to baselines run here.

    python benchmarks/bench_matcher.py [--quick]

Prints: kernel compile time (fresh cache) and first-call time with the disk cache; exact H
subsets/s for n = 100, 150, 200 and the ratio to the numpy sign-table baseline; peak memory
at n = 200; ms per frame (one frame of n ~ 150 against 4 precomputed key frames, all
stages); correspondence accuracy (share of points within 8 px of the truth) for exact,
fast and shape context on articulated outlines with known correspondences.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from numpy_baseline import histogram_numpy, subsets

from kfstudio.model import EdgeSet
from kfstudio.shape import OrderStructureMatcher, ShapeContextMatcher, type_histogram
from kfstudio.synth.outline import correspondence_accuracy, pose_pair

FIRST_CALL = """
import time, numpy as np
t = time.perf_counter()
from kfstudio.model import EdgeSet
from kfstudio.shape import match
r = np.random.default_rng(0)
match(EdgeSet(r.random((12, 2)), r.random(12)), EdgeSet(r.random((12, 2)), r.random(12)))
print(time.perf_counter() - t)
"""

PEAK = """
import resource, numpy as np
from kfstudio.model import EdgeSet
from kfstudio.shape import type_histogram, vote_matrix
r = np.random.default_rng(0)
e = EdgeSet(r.random((200, 2)) * 200, r.random(200) * np.pi)
h = type_histogram(e)
vote_matrix(h, h)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)  # whole process, imports too
"""


def _python(code: str, env: dict) -> float:
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def compile_times() -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        # a fresh cache dir forces compilation (the package's __pycache__ is not used then)
        return _python(FIRST_CALL, env), _python(FIRST_CALL, env)


def random_shape(rng, n):
    return EdgeSet(rng.uniform(0, 200, (n, 2)), rng.uniform(0, np.pi, n))


def best_of(f, repeat=2):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        result = f()
        times.append(time.perf_counter() - t)
    return min(times), result


def kernel_rates(rng, sizes):
    rows = []
    for n in sizes:
        e = random_shape(rng, n)
        dt, h = best_of(lambda e=e: type_histogram(e))
        rows.append((n, math.comb(n, 4), dt, h.n_subsets / dt, len(h.codes)))
    return rows


def baseline_rate(rng, n=80):
    e = random_shape(rng, n)
    combos = subsets(n)
    dt, _ = best_of(lambda: histogram_numpy(e.points, e.angles, combos), repeat=1)
    return len(combos) / dt


def frame_ms(rng, mode, repeat=3):
    keys = [pose_pair(rng, 10.0, spacing=4.0)[0] for _ in range(4)]
    frame = pose_pair(rng, 10.0, spacing=4.0)[1]
    matcher = OrderStructureMatcher(mode=mode)
    prepared = matcher.prepare_many(keys)
    matcher.match_many(prepared, frame)  # warm: key frame caches, kernel load
    dt, _ = best_of(lambda: matcher.match_many(prepared, frame), repeat)
    return 1000 * dt, len(frame)


def accuracy(rng, pairs_per_condition):
    matchers = {
        "exact": OrderStructureMatcher(mode="exact"),
        "fast": OrderStructureMatcher(mode="fast"),
        "exact, raw V, greedy (paper)": OrderStructureMatcher(mode="exact", normalise="raw",
                                                              assignment="greedy"),
        "shape context": ShapeContextMatcher(),
    }
    conditions = {"small pose change (5 deg)": (5.0, 0), "large pose change (20 deg)": (20.0, 0),
                  "small + 40 clutter points": (5.0, 40)}
    table = {}
    for cname, (change, clutter) in conditions.items():
        cases = [pose_pair(rng, change, clutter=clutter, spacing=4.0)
                 for _ in range(pairs_per_condition)]
        for mname, m in matchers.items():
            accs = []
            for a, b, truth in cases:
                accs.append(correspondence_accuracy(m.match(m.prepare(a), b).pairs, truth, b))
            table[(cname, mname)] = float(np.mean(accs))
        sizes = [len(c[0]) for c in cases]
        table[(cname, "points")] = f"{min(sizes)}-{max(sizes)}"
    return matchers, conditions, table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes, fewer pairs")
    args = parser.parse_args()
    rng = np.random.default_rng(12345)
    fresh, cached = compile_times()
    print(f"first call, fresh numba cache (compile): {fresh:.1f} s; "
          f"second process (disk cache): {cached:.2f} s")
    type_histogram(random_shape(rng, 8))
    base = baseline_rate(rng, 60 if args.quick else 80)
    print(f"\nnumpy sign-table baseline: {base / 1e6:.2f} M subsets/s")
    print("exact H   n   subsets     s      M subsets/s  x baseline  types")
    sizes = (100, 150) if args.quick else (100, 150, 200)
    for n, total, dt, rate, types in kernel_rates(rng, sizes):
        print(f"        {n:4d} {total:10,d} {dt:7.3f}  {rate / 1e6:10.1f}  {rate / base:9.1f}x"
              f"  {types:6d}")
    if not args.quick:
        peak = _python(PEAK, dict(os.environ))
        print(f"peak memory (whole process) building exact H and V at n = 200: {peak:.0f} MB")
    for mode in ("exact", "fast"):
        ms, n = frame_ms(rng, mode, 1 if mode == "exact" else 5)
        print(f"{mode:5s} mode: {ms:7.1f} ms per frame (n = {n}, 4 key frames, all stages)")
    matchers, conditions, table = accuracy(rng, 2 if args.quick else 6)
    print("\ncorrespondence accuracy (share within 8 px of the truth)")
    print(f"{'':28s}" + "".join(f"{m[:28]:>30s}" for m in matchers) + "    points")
    for c in conditions:
        print(f"{c:28s}" + "".join(f"{table[(c, m)]:30.3f}" for m in matchers)
              + f"    {table[(c, 'points')]}")


if __name__ == "__main__":
    main()
