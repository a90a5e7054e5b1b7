"""Work over a video's frames in a process pool: each worker opens its own reader (from a
picklable factory, so this package never opens files itself) and runs chunks of frames.

spawn, not fork: forking a process that runs threads (the histogram kernel's pool, a Dask
client, the studio's server) can deadlock the children.

The pool outlives a job: starting a spawned worker (the interpreter, numpy, OpenCV, numba's
cached kernels) costs 1.5-3 s on 2 cores, which every stage of every run paid before
(matching, then the chain pass; in the studio, every re-run after an edit). A job is
told to a worker once: what it needs (the reader's factory and the job's init) is pickled
once into a file in the temporary folder, and a worker reads it with its first chunk of
that job. A pool whose job was cancelled is stopped and a fresh one starts next time; a
job run in this process (one worker: large frames, see ``memory_workers``) first stops the
idle pool, whose processes would otherwise count against its memory budget.
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import os
import pickle
import sys
import tempfile
import threading
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

WORKER: dict = {}  # per process: "frames" (the reader) and what the job's init put there

# Memory per process, measured on 2 cores (benchmarks/memory_peak.py): the main process
# holds about 200 MB + 20 frames at its peak, each worker about 180 MB + 10 frames. A run
# stays under MEMORY_BUDGET by starting fewer workers for large frames (4K: none).
MEMORY_BUDGET = 1 << 30
MAIN_BASE, MAIN_FRAMES = 200 << 20, 20
WORKER_BASE, WORKER_FRAMES = 180 << 20, 10

_SHARED: dict = {}  # "pool": the live ProcessPoolExecutor, "workers": its size
_SHARED_LOCK = threading.Lock()
_BUSY = threading.Lock()  # one job at a time uses the shared pool; others get their own


def memory_workers(workers: int, size: tuple[int, int], budget: int = MEMORY_BUDGET) -> int:
    """How many of ``workers`` fit in ``budget`` bytes for frames of ``size`` (W, H)."""
    frame = int(size[0]) * int(size[1]) * 3
    spare = budget - MAIN_BASE - MAIN_FRAMES * frame
    fit = max(1, spare // (WORKER_BASE + WORKER_FRAMES * frame))
    return int(min(workers, fit)) if workers > 1 else 1


def _init(open_frames: Callable, init: Callable | None, init_args: tuple) -> None:
    old = WORKER.get("frames")
    WORKER.clear()
    close = getattr(old, "close", None)
    if close is not None:
        close()
    WORKER["frames"] = open_frames()
    if init is not None:
        init(WORKER, *init_args)


def map_chunks(open_frames: Callable, fn: Callable, chunks: Sequence[tuple], *,
               workers: int = 1, init: Callable | None = None, init_args: tuple = (),
               done: Callable[[int, object], None] | None = None,
               keep: bool = True) -> list:
    """``fn(WORKER, *chunk)`` for every chunk, in order; ``done(i, result)`` as each
    finishes (an exception it raises cancels the pending chunks). Without ``keep`` the
    results go to ``done`` only and the list is empty (a long video's are never all held).

    open_frames: returns a random-access reader of the video's frames (reader[t]).
    init: ``init(WORKER, *init_args)`` once per process and job (e.g. prepare the key
    frames).
    """
    out = []
    if workers <= 1:
        _release_idle()  # idle workers' memory counts against the budget of an in-process run
        _init(open_frames, init, init_args)
        for i, c in enumerate(chunks):
            result = fn(WORKER, *c)
            if keep:
                out.append(result)
            if done:
                done(i, result)
        return out
    shared = _BUSY.acquire(blocking=False)  # a second concurrent job starts its own pool
    pool = _shared_pool(workers) if shared else _new_pool(workers)
    fd, job = tempfile.mkstemp(prefix="kfstudio-job-", suffix=".pickle")
    try:
        with os.fdopen(fd, "wb") as f:
            pickle.dump((open_frames, init, init_args), f, protocol=pickle.HIGHEST_PROTOCOL)
        token = uuid.uuid4().hex
        with _main_not_rerun():
            futures = [pool.submit(_call, token, job, fn, c) for c in chunks]
        for i in range(len(futures)):
            result = futures[i].result()
            futures[i] = None  # its result is not held past here
            if keep:
                out.append(result)
            if done:
                done(i, result)
    except BaseException:
        # cancelled (done raised), interrupted or failed: stop the workers now rather than
        # wait for the chunks they are running (which can take many seconds)
        _stop(pool)
        if shared:
            _forget(pool)
        raise
    finally:
        with contextlib.suppress(OSError):
            os.remove(job)
        if shared:
            _BUSY.release()
    if not shared:
        pool.shutdown(wait=True)
    return out


def warm_pool(workers: int) -> None:
    """Start the shared pool's ``workers`` processes now and return at once: each costs
    1.5-3 s to spawn and import, which the studio's first "Run matcher" waited for (the
    sample's first pass, two runs each in fresh processes: 12.5 / 12.2 s cold, 9.8 / 9.2 s
    with the pool warmed 6 s before)."""
    if workers <= 1:
        return
    pool = _shared_pool(workers)
    for _ in range(workers):
        pool.submit(_warm)


def _warm() -> None:
    from . import pipeline  # noqa: F401  numpy, OpenCV and the matcher's kernels, loaded


def _new_pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def _shared_pool(workers: int) -> ProcessPoolExecutor:
    """The process-wide pool of ``workers`` processes (a fresh one if the size differs or
    the last one broke)."""
    with _SHARED_LOCK:
        pool = _SHARED.get("pool")
        if pool is not None and (_SHARED["workers"] != workers or _broken(pool)):
            pool.shutdown(wait=False, cancel_futures=True)
            pool = None
        if pool is None:
            pool = _new_pool(workers)
            _SHARED.update(pool=pool, workers=workers)
        return pool


def _broken(pool: ProcessPoolExecutor) -> bool:
    return bool(getattr(pool, "_broken", False)) or bool(getattr(pool, "_shutdown_thread", False))


def _forget(pool: ProcessPoolExecutor) -> None:
    with _SHARED_LOCK:
        if _SHARED.get("pool") is pool:
            _SHARED.clear()


def _release_idle() -> None:
    """Stop the shared pool unless a job is using it."""
    if _BUSY.acquire(blocking=False):
        try:
            shutdown_pool()
        finally:
            _BUSY.release()


@atexit.register
def shutdown_pool() -> None:
    """Stop the shared pool's workers (at exit; tests and long-lived callers may call it)."""
    with _SHARED_LOCK:
        pool = _SHARED.pop("pool", None)
        _SHARED.clear()
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)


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


def _call(token: str, job: str, fn: Callable, chunk: tuple):
    if WORKER.get("job") != token:  # this worker's first chunk of the job
        with open(job, "rb") as f:
            open_frames, init, init_args = pickle.load(f)
        _init(open_frames, init, init_args)
        WORKER["job"] = token
    return fn(WORKER, *chunk)
