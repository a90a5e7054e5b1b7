"""The results cache stays under its cap: least recently used entries go first, the entry
just written never, a read counts as a use; sizes, the environment and the CLI's
``cache info|clear`` and ``--cache-max``."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from kfstudio.cli import main
from kfstudio.io import cache as C


@pytest.fixture(autouse=True)
def _no_cap_left_behind():
    yield
    C.set_cache_max(None)


def _video(tmp_path, name: str):
    p = tmp_path / f"{name}.mp4"
    p.write_bytes(b"not decoded here")
    return p


def _entry(rng) -> np.ndarray:
    return rng.integers(0, 2**31, 25_000).astype(np.int64)  # ~200 KB, incompressible


def test_sizes():
    assert C.parse_size("2G") == 2 * 1024**3
    assert C.parse_size("500M") == 500 * 1024**2
    assert C.parse_size(" 1.5 gb ") == int(1.5 * 1024**3)
    assert C.parse_size("100000") == 100000
    for bad in ("", "5Q", "-1G", "G", "1e9"):
        with pytest.raises(ValueError, match="not a size"):
            C.parse_size(bad)
    assert C.describe_size(812 * 1024) == "812.0 KB" and C.describe_size(3) == "3 B"


def test_the_cap_from_flag_environment_and_default(monkeypatch):
    monkeypatch.delenv("KFSTUDIO_CACHE_MAX", raising=False)
    assert C.cache_max() == C.CACHE_MAX_DEFAULT == 2 * 1024**3
    monkeypatch.setenv("KFSTUDIO_CACHE_MAX", "300M")
    assert C.cache_max() == 300 * 1024**2
    C.set_cache_max(1234)
    assert C.cache_max() == 1234  # the flag wins
    C.set_cache_max(None)
    monkeypatch.setenv("KFSTUDIO_CACHE_MAX", "lots")
    with pytest.raises(C.CacheSettingError, match="KFSTUDIO_CACHE_MAX"):
        C.cache_max()
    with pytest.raises(ValueError, match=">= 0"):
        C.set_cache_max(-1)


def test_least_recently_used_go_first_and_never_past_the_cap(tmp_path):
    rng = np.random.default_rng(0)
    root = tmp_path / "cache"
    a = C.ResultCache(root, _video(tmp_path, "a"))
    b = C.ResultCache(root, _video(tmp_path, "b"))
    for i in range(4):
        a.save_array("kf", f"{i:04x}", _entry(rng))
    size = C.cache_info(root)["bytes"] // 4
    old = time.time() - 100
    for i, p in enumerate(sorted(a.dir.glob("kf-*.npz"))):
        os.utime(p, (old + i, old + i))  # written in order 0, 1, 2, 3
    assert a.load_array("kf", "0000") is not None  # the oldest, read now: used
    before = C.evicted()
    C.set_cache_max(int(3.5 * size))
    b.save_array("regions", "00ff", _entry(rng))  # a fifth entry: two must go
    left = sorted(p.name for p, _, _ in C.cache_entries(root))
    assert left == ["kf-0000.npz", "kf-0003.npz", "regions-00ff.npz"]
    assert C.cache_info(root)["bytes"] <= 3.5 * size
    files, freed = (x - y for x, y in zip(C.evicted(), before, strict=True))
    assert files == 2 and freed > 0
    assert "removed 2 least recently used entries" in C.eviction_note(before)
    # a cap smaller than one entry: everything but the entry just written goes
    C.set_cache_max(1)
    a.save_array("fuse", "0abc", _entry(rng))
    assert [p.name for p, _, _ in C.cache_entries(root)] == ["fuse-0abc.npz"]
    assert not b.dir.exists()  # its folder emptied and removed ...
    b.save_array("regions", "0001", _entry(rng))  # ... and made again when it writes
    assert [p.name for p, _, _ in C.cache_entries(root)] == ["regions-0001.npz"]
    # files that are not the cache's own are left alone
    (root / "notes.txt").write_text("mine")
    assert (root / "notes.txt").exists() and C.eviction_note(C.evicted()) is None


def test_cli_cache_info_clear_and_cache_max(tmp_path, capsys):
    rng = np.random.default_rng(1)
    root = tmp_path / "cache"
    c = C.ResultCache(root, _video(tmp_path, "v"))
    c.save_array("kf", "0001", _entry(rng))
    c.save_array("kf", "0002", _entry(rng))
    (c.dir / "keep.txt").write_text("not an entry")
    assert main(["cache", "info", "--cache", str(root)]) == 0
    out = capsys.readouterr().out
    assert "2 entries for 1 video," in out and "of a cap of 2.0 GB" in out
    assert "frame histograms" not in out
    C.HistogramStore(c).save(["a"], {"0_codes": np.zeros(4096, np.int64)})
    assert main(["cache", "info", "--cache", str(root)]) == 0
    out = capsys.readouterr().out
    assert "3 entries" in out and "of them the studio's frame histograms" in out
    assert main(["cache", "info", "--cache", str(root), "--cache-max", "300M"]) == 0
    assert "of a cap of 300.0 MB" in capsys.readouterr().out
    assert main(["cache", "clear", "--cache", str(root)]) == 0
    assert "removed 3 entries" in capsys.readouterr().out
    assert C.cache_entries(root) == [] and (c.dir / "keep.txt").exists()
    with pytest.raises(SystemExit) as exc:
        main(["cache", "info", "--cache-max", "huge"])
    assert exc.value.code == 2 and "not a size" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["cache", "info", "--cache", str(tmp_path / "file")]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_a_run_says_when_it_removed_entries(tmp_path, capsys, monkeypatch):
    """``kfstudio track`` with a tiny cap: the run works, and says what it removed."""
    from pathlib import Path

    sample = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
    from kfstudio.evaluation.cases import trimmed

    video, _ = trimmed(sample, tmp_path / "clip", 20)
    cache = tmp_path / "cache"
    args = ["track", str(video), "--library", str(sample / "library.kfl"), "--localise",
            "transfer", "--no-fuse", "--cache", str(cache), "--out", str(tmp_path / "t.kft")]
    assert main(args) == 0
    capsys.readouterr()
    assert main([*args, "--cache-max", "1K"]) == 0  # nothing new to write: nothing removed
    assert main([*args[:-2], "--out", str(tmp_path / "u.kft"), "--mirror",
                 "--cache-max", "1K"]) == 0
    err = capsys.readouterr().err
    assert "cache: removed" in err and "least recently used" in err
    assert len(C.cache_entries(cache)) == 1


def test_spilled_correspondences_come_back_at_their_frames():
    # a run's correspondences go to disk chunk by chunk (a long video's would not fit in
    # memory) and come back per key frame at their frames; the folder goes with close
    from kfstudio.io.cache import PairSpill

    rng = np.random.default_rng(5)

    def row():
        m = int(rng.integers(0, 6))
        return (rng.integers(0, 50, m), rng.normal(size=(m, 2)))

    n, truth = 40, {0: [None] * 40, 3: [None] * 40}
    spill = PairSpill()
    folder = Path(spill._dir.name)
    for frames in ([5, 6, 7], [30, 31], [0, 1, 2, 39]):  # in the order chunks finish
        for i in truth:
            rows = [None if f % 7 == 0 else row() for f in frames]
            spill.add(i, frames, rows)
            for f, r in zip(frames, rows, strict=True):
                truth[i][f] = r
    for i, want in truth.items():
        got = spill.take(i, [None] * n)
        for a, b in zip(got, want, strict=True):
            assert (a is None) == (b is None)
            if a is not None:
                np.testing.assert_array_equal(a[0], b[0])
                np.testing.assert_array_equal(a[1], b[1])
    assert spill.take(0, [None] * n) == [None] * n  # taken once
    spill.close()
    assert not folder.exists()
