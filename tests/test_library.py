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
