import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from kfstudio.io.library import LibraryFormatError, read_library, write_library

FIXTURE = Path(__file__).parent / "fixtures" / "library_v1.kfl"


def test_committed_v1_library_loads_forever():
    lib = read_library(FIXTURE)
    assert [k.name for k in lib.keyframes] == ["fixture_upper", "fixture_lower"]
    upper = lib.keyframes[0]
    assert upper.half == "upper" and upper.frame == 10 and upper.step == 3
    assert len(upper.edges) == 12 and upper.joints.shape == (14, 3)
    assert upper.crop.shape == (8, 8, 3) and int(upper.crop[0, 0, 0]) == 100
    assert list(upper.support[0]) == [0, 1] and len(upper.support[13]) == 0
    assert upper.patches.shape == (14, 3, 3, 3)
    assert lib.skeleton.joints[0] == "head"


def test_round_trip(tmp_path):
    lib = read_library(FIXTURE)
    write_library(tmp_path / "x.kfl", lib)
    again = read_library(tmp_path / "x.kfl")
    for a, b in zip(lib.keyframes, again.keyframes, strict=True):
        np.testing.assert_array_equal(a.edges.points, b.edges.points)
        np.testing.assert_array_equal(a.joints, b.joints)
        assert a.box == b.box and a.name == b.name
        for sa, sb in zip(a.silhouettes, b.silhouettes, strict=True):
            np.testing.assert_array_equal(sa, sb)


def _rewrite(tmp_path, edit) -> Path:
    out = tmp_path / "edited.kfl"
    with zipfile.ZipFile(FIXTURE) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "manifest.json":
                manifest = json.loads(data)
                edit(manifest)
                data = json.dumps(manifest).encode()
            dst.writestr(item, data)
    return out


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.update(format_version=2), "made by a newer kfstudio"),
    (lambda m: m.update(format="other"), '"format" must be'),
    (lambda m: m["keyframes"][0].pop("joints"), "key frame 0 .*missing field 'joints'"),
    (lambda m: m["keyframes"][1].update(half="left"), "key frame 1 .*half must be"),
    (lambda m: m["keyframes"][0]["files"].update(edges_points="nope.npy"), "nope.npy is missing"),
    (lambda m: m["keyframes"].append(dict(m["keyframes"][0])), "names must be unique"),
    (lambda m: m["skeleton"].update(edges=[[0, 99]]), "bad skeleton"),
])
def test_invalid_libraries_say_what_is_wrong(tmp_path, edit, message):
    with pytest.raises(LibraryFormatError, match=message):
        read_library(_rewrite(tmp_path, edit))


def test_not_a_library(tmp_path):
    (tmp_path / "x.kfl").write_bytes(b"plain text")
    with pytest.raises(LibraryFormatError, match="not a zip"):
        read_library(tmp_path / "x.kfl")


def _renamed_source(lib, source):
    from dataclasses import replace

    from kfstudio.model import Library

    return Library(lib.skeleton, tuple(replace(k, source=source) for k in lib.keyframes))


def test_merge_keeps_every_key_frame_and_renames_taken_names(tmp_path):
    from kfstudio.cli import main
    from kfstudio.track.keyframes import merge_libraries

    a = _renamed_source(read_library(FIXTURE), "golfer_a.mp4")
    b = _renamed_source(read_library(FIXTURE), "golfer b.mp4")
    merged, notes = merge_libraries([a, b, b])
    assert merged.names() == ["fixture_upper", "fixture_lower", "fixture_upper_golfer_b",
                              "fixture_lower_golfer_b", "fixture_upper_golfer_b_2",
                              "fixture_lower_golfer_b_2"]
    assert len(notes) == 4 and "renamed fixture_upper_golfer_b" in notes[0]
    np.testing.assert_array_equal(merged.keyframes[2].joints, b.keyframes[0].joints)
    write_library(tmp_path / "a.kfl", a)
    write_library(tmp_path / "b.kfl", b)
    assert main(["library", "merge", str(tmp_path / "a.kfl"), str(tmp_path / "b.kfl"),
                 "--out", str(tmp_path / "ab.kfl")]) == 0
    again = read_library(tmp_path / "ab.kfl")
    assert again.names() == merged.names()[:4]
    assert {k.source for k in again.keyframes} == {"golfer_a.mp4", "golfer b.mp4"}


def test_merge_reorders_joints_of_the_same_skeleton_and_refuses_another(tmp_path):
    from dataclasses import replace

    from kfstudio.cli import main
    from kfstudio.model import Library, Skeleton
    from kfstudio.track.keyframes import merge_libraries

    a = read_library(FIXTURE)
    sk = a.skeleton
    order = list(range(len(sk.joints)))[::-1]
    back = [order.index(i) for i in range(len(order))]
    rev = Skeleton(tuple(sk.joints[i] for i in order),
                   tuple((back[i], back[j]) for i, j in sk.edges),
                   tuple(-1 if sk.parents[i] < 0 else back[sk.parents[i]] for i in order),
                   tuple(sorted(back[i] for i in sk.upper)),
                   tuple(sorted(back[i] for i in sk.lower)),
                   tuple(back[sk.mirror[i]] for i in order))
    b = Library(rev, tuple(replace(k, name=f"{k.name}_rev", joints=k.joints[order],
                                   support=tuple(k.support[i] for i in order),
                                   patches=k.patches[order]) for k in a.keyframes))
    merged, _ = merge_libraries([a, b])
    for k, kb in zip(merged.keyframes[2:], a.keyframes, strict=True):
        np.testing.assert_array_equal(k.joints, kb.joints)
        assert [list(s) for s in k.support] == [list(s) for s in kb.support]
    other = Library(Skeleton(("a", "b"), ((0, 1),), (-1, 0), (0, 1), (), (1, 0)), ())
    with pytest.raises(ValueError, match="cannot be merged"):
        merge_libraries([a, other])
    write_library(tmp_path / "a.kfl", a)
    assert main(["library", "merge", str(tmp_path / "a.kfl"), "--out",
                 str(tmp_path / "x.kfl")]) == 2
