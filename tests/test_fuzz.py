"""Every loader against mutated, oversized and hostile input: only success or the format's
own error, bombs refused before they inflate, paths confined. The long run (10,000 inputs
per loader) is benchmarks/fuzz_loaders.py."""

from __future__ import annotations

import json
import random
import time
import tracemalloc
import zipfile

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kfstudio.io.library import LibraryFormatError, read_library
from kfstudio.io.track import TrackFormatError, read_track
from kfstudio.io.truth import TruthFormatError, read_truth
from tests.fuzzing import FIXTURE, loaders, mutate, run_case, write_bomb

CASES = 300
GiB = 1 << 30
HUGE = 1234567.25  # written as 1e999, which JSON reads as inf


@pytest.fixture(scope="module")
def all_loaders(tmp_path_factory):
    return {L.name: L for L in loaders(tmp_path_factory.mktemp("seeds"))}


@pytest.mark.parametrize("name", ["library", "track", "truth", "masks", "params", "boxes",
                                  "project", "skeleton", "coco", "cvat", "dlc", "openpose",
                                  "slp", "nwb", "labelstudio"])
def test_mutated_files_end_in_the_formats_own_error(all_loaders, tmp_path, name):
    if name not in all_loaders:
        pytest.skip(f"no {name} seed: sleap-io is absent (pip install 'kfstudio[formats]')")
    loader = all_loaders[name]
    assert run_case(loader, loader.seeds[0], tmp_path / f"seed{loader.suffix}") is None
    rng = random.Random(name)
    # HDF5 files are each read in a process of their own (io.sleap): fewer of them here,
    # 2,000 each in benchmarks/fuzz_loaders.py
    cases = CASES // 5 if name in ("slp", "nwb") else CASES
    problems = [p for _ in range(cases)
                if (p := run_case(loader, mutate(loader, rng.choice(loader.seeds), rng),
                                  tmp_path / f"case{loader.suffix}"))]
    assert problems == []


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True, allow_infinity=True)
    | st.integers(min_value=-(2**70), max_value=2**70) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                 max_size=4),
    max_leaves=12)


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=JSON_VALUES, where=st.integers(0, 2**32))
def test_any_json_value_anywhere_is_refused_or_read(all_loaders, tmp_path, value, where):
    rng = random.Random(where)
    for name in ("library", "track", "truth", "params", "project"):
        loader = all_loaders[name]
        data = mutate(loader, loader.seeds[0], rng, value)
        assert run_case(loader, data, tmp_path / f"h{loader.suffix}") is None, name


def _manifest_and_arrays():
    with zipfile.ZipFile(FIXTURE) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist() if i.filename != "manifest.json"}


@pytest.mark.parametrize("declare", [None, 1000], ids=["honest", "lying"])
def test_a_2_gib_bomb_is_refused_at_once_in_little_memory(tmp_path, declare):
    bomb = tmp_path / "bomb.kfl"
    write_bomb(bomb, _manifest_and_arrays(), "manifest.json", 2 * GiB, declare)
    assert bomb.stat().st_size < 16 << 20
    tracemalloc.start()
    t = time.perf_counter()
    with pytest.raises(LibraryFormatError, match=r"manifest\.json"):
        read_library(bomb)
    elapsed = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert elapsed < 1.0 and peak < 100 << 20, (elapsed, peak)


def test_a_track_bomb_and_a_huge_array_header_are_refused(all_loaders, tmp_path):
    seed = all_loaders["track"].seeds[0]
    (tmp_path / "ok.kft").write_bytes(seed)
    with zipfile.ZipFile(tmp_path / "ok.kft") as zf:
        meta = zf.read("track.json")
    write_bomb(tmp_path / "bomb.kft", {"track.json": meta}, "arrays.npz", 2 * GiB)
    t = time.perf_counter()
    with pytest.raises(TrackFormatError, match=r"arrays\.npz declares"):
        read_track(tmp_path / "bomb.kft")
    assert time.perf_counter() - t < 1.0
    # a 27 KB .npy declaring 8 TiB: refused from its header, nothing allocated
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (549755813888, 2), }"
    npy = b"\x93NUMPY\x01\x00" + len(header.ljust(118) + "\n").to_bytes(2, "little") + \
        (header.ljust(118) + "\n").encode() + bytes(27_000)
    members = _manifest_and_arrays()
    with zipfile.ZipFile(FIXTURE) as zf:
        manifest = zf.read("manifest.json")
    members["keyframes/000/edges_points.npy"] = npy
    with zipfile.ZipFile(tmp_path / "npy.kfl", "w") as zf:
        for name, raw in {**members, "manifest.json": manifest}.items():
            zf.writestr(name, raw)
    with pytest.raises(LibraryFormatError, match="declares shape"):
        read_library(tmp_path / "npy.kfl")


def _rewrite_manifest(tmp_path, edit):
    with zipfile.ZipFile(FIXTURE) as src:
        members = {i.filename: src.read(i) for i in src.infolist()}
    manifest = json.loads(members["manifest.json"])
    edit(manifest)
    members["manifest.json"] = json.dumps(manifest).replace(str(HUGE), "1e999").encode()
    out = tmp_path / "edited.kfl"
    with zipfile.ZipFile(out, "w") as zf:
        for name, raw in members.items():
            zf.writestr(name, raw)
    return out


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["keyframes"][0]["joints"][2].__setitem__(0, float("nan")), "NaN is not"),
    (lambda m: m["keyframes"][0]["joints"][2].__setitem__(0, HUGE), "joints .*not finite"),
    (lambda m: m["keyframes"][0].update(box=[0, 0, HUGE, 5]), "box must be finite"),
    (lambda m: m["keyframes"][0].update(frame=2**62), "frame must be in"),
    (lambda m: m["keyframes"][0].update(frame=1e30), "frame must be in"),
    (lambda m: m["keyframes"][0].update(frame=-2), "frame must be in"),
    (lambda m: m["keyframes"][0].update(step=0), "step must be in"),
    (lambda m: m["keyframes"][0].update(step=-3), "step must be in"),
    (lambda m: m["keyframes"][0]["files"].update(support="../../etc/passwd"), "missing"),
])
def test_values_are_checked_where_they_are_read(tmp_path, edit, message):
    with pytest.raises(LibraryFormatError, match=message):
        read_library(_rewrite_manifest(tmp_path, edit))


def test_traversal_member_names_are_refused(tmp_path):
    with zipfile.ZipFile(FIXTURE) as src, zipfile.ZipFile(tmp_path / "t.kfl", "w") as dst:
        for i in src.infolist():
            dst.writestr(i, src.read(i))
        dst.writestr("../../outside.json", b"{}")
    with pytest.raises(LibraryFormatError, match="not allowed"):
        read_library(tmp_path / "t.kfl")


def test_truth_with_a_nan_joint_or_an_inf_box_is_refused(all_loaders, tmp_path):
    doc = json.loads(all_loaders["truth"].seeds[0])
    doc["frames"][1]["joints"][0][0] = float("nan")
    (tmp_path / "t.json").write_text(json.dumps(doc))
    with pytest.raises(TruthFormatError, match="NaN is not a number"):
        read_truth(tmp_path / "t.json")
    doc["frames"][1]["joints"][0][0] = HUGE
    (tmp_path / "t.json").write_text(json.dumps(doc).replace(str(HUGE), "1e999"))
    with pytest.raises(TruthFormatError, match="frame 1: joints holds a value that is not"):
        read_truth(tmp_path / "t.json")
    doc = json.loads(all_loaders["truth"].seeds[0])
    doc["frames"][0]["box"][2] = HUGE
    (tmp_path / "t.json").write_text(json.dumps(doc).replace(str(HUGE), "1e999"))
    with pytest.raises(TruthFormatError, match="box must be finite"):
        read_truth(tmp_path / "t.json")


# -- small inputs that declare large things are refused by their declared size ----------------
def _peak(fn):
    tracemalloc.start()
    try:
        fn()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak


def test_a_track_declaring_ten_million_frames_is_refused_before_allocating(all_loaders,
                                                                           tmp_path):
    seed = tmp_path / "seed.kft"
    seed.write_bytes(all_loaders["track"].seeds[0])
    with zipfile.ZipFile(seed) as zf:
        meta = json.loads(zf.read("track.json"))
        arrays = zf.read("arrays.npz")
    meta["n_frames"] = 10_000_000
    big = tmp_path / "big.kft"
    with zipfile.ZipFile(big, "w") as zf:
        zf.writestr("track.json", json.dumps(meta))
        zf.writestr("arrays.npz", arrays)

    def read():
        with pytest.raises(TrackFormatError, match="frame joints allowed"):
            read_track(big)
    assert _peak(read) < 50 * 2**20


def test_a_library_with_a_500_mib_points_member_is_refused_before_inflating(tmp_path):
    import numpy as np

    with zipfile.ZipFile(FIXTURE) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
        manifest = json.loads(members["manifest.json"])
    name = manifest["keyframes"][0]["files"]["edges_points"]
    header = np.lib.format.header_data_from_array_1_0(np.zeros((2, 2)))
    header["shape"] = (500 * 2**20 // 16, 2)
    buf = __import__("io").BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    big = tmp_path / "big.kfl"
    with zipfile.ZipFile(big, "w", zipfile.ZIP_DEFLATED) as zf:
        for n, data in members.items():
            if n == name:
                with zf.open(n, "w", force_zip64=True) as fh:
                    fh.write(buf.getvalue())
                    for _ in range(500):
                        fh.write(bytes(2**20))
            else:
                zf.writestr(n, data)
    assert big.stat().st_size < 2 * 2**20

    def read():
        with pytest.raises(LibraryFormatError, match="more than"):
            read_library(big)
    assert _peak(read) < 100 * 2**20


def test_json_of_millions_of_tiny_items_is_refused_before_parsing(tmp_path):
    path = tmp_path / "truth.json"
    path.write_bytes(b"[" + b"0," * (8 * 2**20) + b"0]")

    def read():
        with pytest.raises(TruthFormatError, match="values, more than"):
            read_truth(path)
    assert _peak(read) < 200 * 2**20


def test_frames_beyond_the_pixel_limit_are_refused_before_decoding(tmp_path, monkeypatch):
    import cv2
    import numpy as np

    from kfstudio.io import open_video, write_video
    from kfstudio.io.video import VideoError

    write_video(tmp_path / "v.mp4", iter([np.zeros((480, 640, 3), np.uint8)] * 3), 25.0,
                (640, 480))
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "0001.png"), np.zeros((480, 640, 3), np.uint8))
    monkeypatch.setenv("KFSTUDIO_MAX_PIXELS", str(640 * 480 - 1))
    for source in (tmp_path / "v.mp4", folder):
        with pytest.raises(VideoError, match="640x480 pixels, more than"):
            open_video(source)
    monkeypatch.setenv("KFSTUDIO_MAX_PIXELS", str(640 * 480))
    with open_video(tmp_path / "v.mp4") as v:
        assert len(v) == 3
