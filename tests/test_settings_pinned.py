"""Matching settings fixed per library (Library.settings): a key frame added, removed or
edited changes no other key frame's matches, and the settings travel with the library."""

from __future__ import annotations

import json
import zipfile
from dataclasses import replace

import numpy as np
import pytest

from kfstudio.io.library import LibraryFormatError, read_library, write_library
from kfstudio.model import Library
from kfstudio.track.pipeline import PipelineOptions, group_settings, half_settings, pinned
from tests.test_studio_session import SAMPLE, _short_clip


def _grown(lib: Library, name: str = "extra") -> Library:
    """The library with one more upper key frame, twice the size of the first."""
    k = next(k for k in lib.keyframes if k.half == "upper")
    big = replace(k, name=name, edges=replace(k.edges, points=k.edges.points * 2.0), step=9)
    return replace(lib, keyframes=lib.keyframes + (big,))


def test_fixed_settings_do_not_move_when_a_key_frame_is_added():
    lib = read_library(SAMPLE / "library.kfl")
    options = PipelineOptions()
    fixed = pinned(lib)
    assert group_settings(fixed, options) == group_settings(lib, options)  # same as derived
    grown = _grown(fixed)
    assert group_settings(grown, options) == group_settings(fixed, options)
    # derived from the key frames instead, the half's radius and step move with the new one
    assert group_settings(_grown(lib), options)["upper"] != group_settings(lib, options)["upper"]
    # a half seen for the first time is added, the others kept
    no_lower = replace(lib, keyframes=tuple(k for k in lib.keyframes if k.half != "lower"))
    p = pinned(no_lower)
    assert set(p.settings) == {"upper"}
    again = pinned(replace(p, keyframes=lib.keyframes))
    assert again.settings["upper"] == p.settings["upper"] and "lower" in again.settings


def test_settings_travel_with_the_library_file(tmp_path):
    lib = read_library(SAMPLE / "library.kfl")
    assert lib.settings is None  # written before the settings were kept: derived
    write_library(tmp_path / "a.kfl", _grown(pinned(lib)))
    back = read_library(tmp_path / "a.kfl")
    assert back.settings == pinned(lib).settings
    write_library(tmp_path / "b.kfl", lib)  # a library without them is written derived
    assert read_library(tmp_path / "b.kfl").settings == half_settings(lib.keyframes)
    for bad in ({"upper": {"step": 0, "height": 10}}, {"middle": {"step": 2}}, [1],
                {"upper": {"step": 3, "height": -1}}):
        path = tmp_path / "bad.kfl"
        with zipfile.ZipFile(tmp_path / "a.kfl") as src, zipfile.ZipFile(path, "w") as dst:
            for item in src.infolist():
                data = src.read(item)
                if item.filename == "manifest.json":
                    doc = json.loads(data)
                    doc["settings"] = bad
                    data = json.dumps(doc).encode()
                dst.writestr(item, data)
        with pytest.raises(LibraryFormatError, match=r"settings|step|height"):
            read_library(path)


def test_a_key_frame_added_to_a_fixed_library_is_matched_alone(tmp_path):
    from kfstudio.analysis import analyse

    clip = _short_clip(tmp_path, 12)
    lib = pinned(read_library(SAMPLE / "library.kfl"))
    cache = tmp_path / "cache"
    first = analyse(clip, lib, cache_dir=cache)
    assert len(first.recomputed) == len(lib.keyframes)
    grown = _grown(lib)
    second = analyse(clip, grown, cache_dir=cache)
    assert second.recomputed == ("extra",)  # only the new one
    k = len(lib.keyframes)
    assert np.array_equal(second.results.distances[:, :k], first.results.distances)
    fresh = analyse(clip, grown, cache_dir=tmp_path / "fresh")  # cached == fresh
    assert np.array_equal(fresh.results.distances, second.results.distances)


def test_the_studio_fixes_them_at_the_first_run_and_keeps_them(tmp_path):
    from kfstudio.studio.session import Session

    s = Session(SAMPLE / "video.mp4", tmp_path / "proj")
    lib = read_library(SAMPLE / "library.kfl")
    fixed = s.pin_settings(lib)
    assert fixed.settings == pinned(lib).settings
    assert json.loads((tmp_path / "proj" / "settings.json").read_text()) == fixed.settings
    assert s.pin_settings(_grown(lib)).settings == fixed.settings  # kept
    s.close()
    again = Session(SAMPLE / "video.mp4", tmp_path / "proj")
    assert again.settings == fixed.settings
    again.close()
    (tmp_path / "proj" / "settings.json").write_text("{not json")
    damaged = Session(SAMPLE / "video.mp4", tmp_path / "proj")
    assert damaged.settings == {} and any("settings.json" in r for r in damaged.recovery)
    damaged.close()
