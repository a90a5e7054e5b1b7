"""Work over a video's frames in a process pool: each worker opens its own reader (from a
picklable factory, so this package never opens files itself) and runs chunks of frames.

spawn, not fork: forking a process that runs threads (the histogram kernel's pool, a Dask
client, the studio's server) can deadlock the children.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

WORKER: dict = {}  # per process: "frames" (the reader) and what the job's init put there

# Memory per process, measured on 2 cores (benchmarks/memory_peak.py): the main process
# holds about 200 MB + 20 frames at its peak, each worker about 180 MB + 10 frames. A run
# stays under MEMORY_BUDGET by starting fewer workers for large frames (4K: none).
MEMORY_BUDGET = 1 << 30
MAIN_BASE, MAIN_FRAMES = 200 << 20, 20
WORKER_BASE, WORKER_FRAMES = 180 << 20, 10


def memory_workers(workers: int, size: tuple[int, int], budget: int = MEMORY_BUDGET) -> int:
    """How many of ``workers`` fit in ``budget`` bytes for frames of ``size`` (W, H)."""
    frame = int(size[0]) * int(size[1]) * 3
    spare = budget - MAIN_BASE - MAIN_FRAMES * frame
    fit = max(1, spare // (WORKER_BASE + WORKER_FRAMES * frame))
    return int(min(workers, fit)) if workers > 1 else 1


def _init(open_frames: Callable, init: Callable | None, init_args: tuple) -> None:
    WORKER.clear()
    WORKER["frames"] = open_frames()
    if init is not None:
        init(WORKER, *init_args)


def map_chunks(open_frames: Callable, fn: Callable, chunks: Sequence[tuple], *,
               workers: int = 1, init: Callable | None = None, init_args: tuple = (),
               done: Callable[[int, object], None] | None = None) -> list:
    """``fn(WORKER, *chunk)`` for every chunk, in order; ``done(i, result)`` as each
    finishes (an exception it raises cancels the pending chunks).

    open_frames: returns a random-access reader of the video's frames (reader[t]).
    init: ``init(WORKER, *init_args)`` once per process (e.g. prepare the key frames).
    """
    out = []
    if workers <= 1:
        _init(open_frames, init, init_args)
        for i, c in enumerate(chunks):
            out.append(fn(WORKER, *c))
            if done:
                done(i, out[-1])
        return out
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init,
                               initargs=(open_frames, init, init_args))
    try:
        with _main_not_rerun():
            futures = [pool.submit(_call, fn, c) for c in chunks]
        for i, fut in enumerate(futures):
            out.append(fut.result())
            if done:
                done(i, out[-1])
    except BaseException:
        # cancelled (done raised), interrupted or failed: stop the workers now rather than
        # wait for the chunks they are running (which can take many seconds)
        _stop(pool)
        raise
    pool.shutdown(wait=True)
    return out


def _stop(pool: ProcessPoolExecutor) -> None:
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=2.0)


@contextlib.contextmanager
def _main_not_rerun():
    """While workers start, hide the main script from them: a spawned worker re-runs the
    main script to rebuild its namespace, so a plain script calling ``analyse(...,
    workers=2)`` without ``if __name__ == "__main__":`` would start workers from every
    worker (multiprocessing's bootstrapping error). Everything the workers run lives in
    kfstudio's modules; they never need the user's script."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    spec = getattr(main, "__spec__", None)
    if main is None or path is None or spec is not None:
        yield  # run as a module (python -m ...) or interactively: re-importing is harmless
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


def _call(fn: Callable, chunk: tuple):
    return fn(WORKER, *chunk)
