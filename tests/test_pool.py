"""The process pool shared by the stages: workers outlive a job, each job is told to every
worker it reaches, a cancelled job leaves a working pool behind."""

from __future__ import annotations

import functools
import os

import pytest

from kfstudio.track import pool


class Frames:
    """A stand-in reader: frame t is t times ``factor``."""

    def __init__(self, factor: int) -> None:
        self.factor = factor

    def __getitem__(self, t: int) -> int:
        return t * self.factor


def _init(worker: dict, offset: int) -> None:
    worker["offset"] = offset


def _chunk(worker: dict, frames) -> list:
    return [(worker["frames"][t] + worker["offset"], os.getpid()) for t in frames]


def _run(factor: int, offset: int, workers: int, done=None) -> list:
    chunks = [(list(range(s, s + 3)),) for s in range(0, 24, 3)]
    out = pool.map_chunks(functools.partial(Frames, factor), _chunk, chunks, workers=workers,
                          init=_init, init_args=(offset,), done=done)
    return [r for c in out for r in c]


def test_jobs_share_the_workers_and_each_sees_its_own_init():
    pool.shutdown_pool()
    one = _run(2, 100, workers=1)
    first = _run(2, 100, workers=2)
    second = _run(3, 7, workers=2)  # another reader and init on the same processes
    assert [v for v, _ in first] == [v for v, _ in one] == [2 * t + 100 for t in range(24)]
    assert [v for v, _ in second] == [3 * t + 7 for t in range(24)]
    pids = {p for _, p in first} | {p for _, p in second}
    assert os.getpid() not in pids and len(pids) <= 2  # the same two workers served both
    pool.shutdown_pool()


def test_a_cancelled_job_stops_its_workers_and_the_next_one_starts_fresh():
    pool.shutdown_pool()
    before = {p for _, p in _run(1, 0, workers=2)}

    def cancel(i, result):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run(1, 0, workers=2, done=cancel)
    after = _run(5, 1, workers=2)
    assert [v for v, _ in after] == [5 * t + 1 for t in range(24)]
    assert not before & {p for _, p in after}  # new processes
    pool.shutdown_pool()


def test_no_job_file_is_left_behind(tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # read TMPDIR again
    _run(1, 0, workers=2)
    with pytest.raises(KeyboardInterrupt):
        _run(1, 0, workers=2, done=lambda i, r: (_ for _ in ()).throw(KeyboardInterrupt()))
    assert not list(tmp_path.glob("kfstudio-job-*"))
    pool.shutdown_pool()


def test_an_in_process_job_releases_the_idle_workers():
    pool.shutdown_pool()
    _run(1, 0, workers=2)
    assert pool._SHARED.get("pool") is not None
    assert [v for v, _ in _run(1, 4, workers=1)] == [t + 4 for t in range(24)]
    assert pool._SHARED.get("pool") is None  # their memory is not kept beside this job's


def test_a_warmed_pool_has_its_processes_started_and_serves_the_next_job():
    pool.shutdown_pool()
    pool.warm_pool(1)  # one worker runs in this process: nothing to start
    assert pool._SHARED.get("pool") is None
    pool.warm_pool(2)
    warm = pool._SHARED["pool"]
    started = {p.pid for p in warm._processes.values()}
    assert len(started) == 2
    out = _run(2, 1, workers=2)
    assert pool._SHARED["pool"] is warm and {p for _, p in out} <= started
    pool.shutdown_pool()
