"""Frame histograms kept on disk (``io.cache.HistogramStore``): a packed histogram is the one
that was built, a damaged one is never used, and matching with kept histograms gives exactly
what building them gives, on random edge sets and on a video."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from kfstudio.io import cache as C
from kfstudio.io import open_video
from kfstudio.shape import OrderStructureMatcher, type_histogram, vote_matrix
from kfstudio.shape.histogram import pack_histogram, unpack_histogram
from kfstudio.track import pipeline as P

from .conftest import random_edges


@pytest.fixture(autouse=True)
def _no_cap_left_behind():
    yield
    C.set_cache_max(None)


def _sampling(m: OrderStructureMatcher, radius):
    return m.frame_sampling(radius)


@pytest.mark.parametrize("seed", range(6))
def test_a_packed_histogram_is_the_one_built(seed):
    rng = np.random.default_rng(seed)
    m = OrderStructureMatcher()
    key, frame = random_edges(rng, int(rng.integers(20, 60))), random_edges(rng, 50)
    radius = float(rng.uniform(30, 80))
    built = m.frame_histogram(frame, radius)
    packed = pack_histogram(built)
    assert packed is not None and packed["rows"].dtype == np.uint16
    back = unpack_histogram(frame, packed, **_sampling(m, radius))
    np.testing.assert_array_equal(back.codes, built.codes)
    assert back.n_subsets == built.n_subsets and back.rho == built.rho
    assert (back.sparse != built.sparse).nnz == 0
    prepared = m.prepare(key, radius)
    np.testing.assert_array_equal(vote_matrix(prepared, back), vote_matrix(prepared, built))
    a, b = m.match(prepared, frame, frame_hist=built), m.match(prepared, frame, frame_hist=back)
    np.testing.assert_array_equal(a.pairs, b.pairs)
    assert a.distance == b.distance and a.own_cost == b.own_cost


def test_a_damaged_or_dense_histogram_is_not_used():
    rng = np.random.default_rng(1)
    m = OrderStructureMatcher()
    frame = random_edges(rng, 40)
    packed = pack_histogram(m.frame_histogram(frame, 50.0))
    fits = functools.partial(unpack_histogram, **_sampling(m, 50.0))
    assert fits(frame, packed) is not None
    assert fits(random_edges(rng, 10), packed) is None  # rows beyond the edges
    assert fits(frame, {**packed, "counts": packed["counts"][:-1]}) is None
    assert fits(frame, {k: v for k, v in packed.items() if k != "codes"}) is None
    assert fits(frame, {**packed, "per_column": packed["per_column"][:-4]}) is None
    assert pack_histogram(type_histogram(frame, representation="dense")) is None


class _Store:
    """In memory, counting what was read and written (pickled into each worker: only for
    one process)."""

    def __init__(self):
        self.kept, self.loads, self.hits, self.saves = {}, 0, 0, 0

    def load(self, signature):
        self.loads += 1
        key = C.digest(*signature)
        self.hits += key in self.kept
        return self.kept.get(key)

    def save(self, signature, arrays):
        self.saves += 1
        self.kept[C.digest(*signature)] = dict(arrays)
        return True


@pytest.fixture(scope="module")
def sample():
    from pathlib import Path

    from kfstudio.io.library import read_library
    from kfstudio.track.pipeline import pinned

    folder = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
    library = pinned(read_library(folder / "library.kfl"))
    video = folder / "video.mp4"
    with open_video(video) as v:
        frames = [v[f] for f in range(100, 112)]
    # regions around the player, as the key frames' (the first one's box shifted a little)
    boxes = np.array([np.add(library.keyframes[0].box, [2 * i, 0, 2 * i, 0])
                      for i in range(len(frames))], np.float64)
    return library, frames, boxes


class _Frames:
    def __init__(self, frames):
        self.frames = frames

    def __getitem__(self, i):
        return self.frames[i]


def test_matching_with_kept_histograms_is_matching_with_built_ones(sample, monkeypatch):
    library, frames, boxes = sample
    options = P.PipelineOptions(prune=False)
    idx = list(range(len(frames)))
    prep = P.PreparedLibrary(library, options)
    worker = {"frames": _Frames(frames), "prep": prep}
    built = P._run_chunk(worker, idx, boxes, None)
    store = _Store()
    first = P._run_chunk(worker, idx, boxes, None, None, store)
    # one entry of edges and one of histograms per half
    assert store.saves == 2 * len(prep.groups) and store.hits == 0
    # a key frame matched alone later reads no frame and builds no histogram: its half's
    # edges and histograms are read back
    only = [i for i, k in enumerate(library.keyframes) if k.half == "upper"][:1]
    worker["prep"] = P.PreparedLibrary(library, options, only)
    monkeypatch.setattr(OrderStructureMatcher, "frame_histogram",
                        lambda *a: pytest.fail("a kept histogram was built again"))
    monkeypatch.setattr(P, "frame_edges", lambda *a: pytest.fail("kept edges were found again"))
    monkeypatch.setattr(_Frames, "__getitem__", lambda *a: pytest.fail("a frame was read"))
    alone = P._run_chunk(worker, idx, boxes, None, only, store)
    assert store.hits == 2 and store.saves == 2 * len(prep.groups)
    for b, f, a in zip(built, first, alone, strict=True):
        for part in range(4):
            np.testing.assert_array_equal(np.asarray(b[part]), np.asarray(f[part]))
        np.testing.assert_array_equal(a[0], b[0][only])
        np.testing.assert_array_equal(a[2], b[2][only])
    # other regions: other edges, so the kept ones are not taken for them
    monkeypatch.undo()
    moved = P._run_chunk(worker, idx, boxes + [5, 5, 5, 5], None, only, store)
    assert store.hits == 2 and len(moved) == len(frames)


def test_kept_edges_are_the_edges_found_and_a_damaged_entry_is_not_used(sample):
    _, frames, boxes = sample
    from kfstudio.model import EdgeSet

    edges = [P.frame_edges(f, b, "upper", 3) for f, b in zip(frames, boxes, strict=True)]
    edges.append(EdgeSet(np.zeros((0, 2)), np.zeros(0)))  # a frame with no edge points
    edges.append(EdgeSet(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([0.1, 0.2]),
                         np.array([0, 1], np.int32)))  # with parts
    back = P._unpack_edges(P._pack_edges(edges), len(edges))
    for e, b in zip(edges, back, strict=True):
        np.testing.assert_array_equal(e.points, b.points)
        np.testing.assert_array_equal(e.angles, b.angles)
        assert (e.part is None) == (b.part is None)
        if e.part is not None:
            np.testing.assert_array_equal(e.part, b.part)
            assert e.part.dtype == b.part.dtype
        # what the histograms' key reads of them is the same
        assert C.digest(e.points, e.angles) == C.digest(b.points, b.angles)
    packed = P._pack_edges(edges)
    assert P._unpack_edges(packed, len(edges) - 1) is None  # another chunk
    assert P._unpack_edges({k: v for k, v in packed.items() if k != "edges_angles"},
                           len(edges)) is None
    assert P._unpack_edges({**packed, "edges_points": packed["edges_points"][:-1]},
                           len(edges)) is None
    assert P._unpack_edges({**packed, "edges_counts": np.array(["x"] * len(edges))},
                           len(edges)) is None
    assert P._chunk_edges(None, None, [], [], None) == []  # an empty chunk reads nothing


def test_the_store_keeps_one_video_under_its_share_of_the_cap(tmp_path):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"not decoded here")
    store = C.HistogramStore(C.ResultCache(tmp_path / "cache", video))
    arrays = {"0_codes": np.zeros(1000, np.int64)}
    C.set_cache_max(int(8000 / C.HISTOGRAM_SHARE) + 2000)  # room for one entry, not two
    assert store.save(["a"], arrays)
    assert store.load(["a"])["0_codes"].shape == (1000,)
    assert not store.save(["b"], arrays) and store.load(["b"]) is None
    assert store.held() > 8000


def test_a_histogram_never_displaces_a_result_but_takes_an_older_videos_place(tmp_path):
    def store(root, name):
        p = tmp_path / name
        p.write_bytes(name.encode())
        cache = C.ResultCache(tmp_path / root, p)
        return cache, C.HistogramStore(cache)

    _, old = store("cache", "old.mp4")
    new_cache, new = store("cache", "new.mp4")
    arrays = {"0_codes": np.arange(2000, dtype=np.int64)}  # 16 KB
    result = np.arange(3000.0)  # 24 KB
    C.set_cache_max(70_000)
    assert old.save(["a"], arrays)
    new_cache.save_arrays("kf", "0001", compress=False, result=result)
    assert new.save(["b"], arrays) and old.held() > 0  # 57 KB: it fits
    assert new.save(["c"], arrays) and old.held() == 0  # in the old video's histogram's place
    assert new_cache.load_arrays("kf", "0001") is not None
    # nothing but a result to make room with: the histogram is not kept, the result stays
    lone_cache, lone = store("lone", "lone.mp4")
    lone_cache.save_arrays("kf", "0001", compress=False, result=result)
    C.set_cache_max(40_000)
    assert not lone.save(["d"], arrays) and lone.held() == 0
    assert lone_cache.load_arrays("kf", "0001") is not None
