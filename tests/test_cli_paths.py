"""Paths and empty inputs end in one line and exit 2, before any work is done."""

from __future__ import annotations

from pathlib import Path

import pytest

from kfstudio.cli import main

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


@pytest.mark.parametrize("out", ["", "DIR", "missing/x.kft"])
def test_track_out_that_cannot_be_written_is_refused_up_front(tmp_path, capsys, out):
    out = str(tmp_path) if out == "DIR" else out and str(tmp_path / out)
    with pytest.raises(SystemExit) as exc:
        main(["track", str(SAMPLE / "video.mp4"), "--library", str(SAMPLE / "library.kfl"),
              "--out", out])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--out" in err and ("folder" in err or "empty" in err)


def test_a_library_without_key_frames_is_one_line(tmp_path, capsys):
    from kfstudio.io.library import read_library, write_library
    from kfstudio.model import Library

    empty = tmp_path / "empty.kfl"
    write_library(empty, Library(read_library(SAMPLE / "library.kfl").skeleton, ()))
    assert main(["track", str(SAMPLE / "video.mp4"), "--library", str(empty), "--out",
                 str(tmp_path / "t.kft")]) == 2
    assert "no key frames" in capsys.readouterr().err
    assert main(["batch", str(SAMPLE), "--library", str(empty), "--out",
                 str(tmp_path / "b")]) == 2


def test_an_unwritable_file_is_an_error_not_a_crash(tmp_path, capsys, monkeypatch):
    from kfstudio import cli_pipeline

    def refuse(*_a, **_k):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x.kfl"))

    monkeypatch.setattr("kfstudio.io.library.write_library", refuse)
    lib = str(SAMPLE / "library.kfl")
    assert cli_pipeline is not None
    assert main(["library", "merge", lib, lib, "--out", str(tmp_path / "x.kfl")]) == 2
    assert "Permission denied" in capsys.readouterr().err


def test_a_video_named_dots_gets_a_project_inside_the_projects_folder(tmp_path):
    from kfstudio.io import open_video, write_video
    from kfstudio.studio.session import Session, safe_stem

    video = tmp_path / "...mp4"
    with open_video(SAMPLE / "video.mp4") as v:
        write_video(video, (v[i] for i in range(3)), v.fps, v.size)
    root = tmp_path / "projects"
    folder = root / safe_stem(video)
    assert folder.resolve().parent == root.resolve()
    s = Session(video, folder)
    s.edit("add_keyframe", frame=1, name="k", half="upper")
    s.close()
    assert (folder / "project.json").exists() and not (tmp_path / "project.json").exists()
    assert safe_stem("a b.mp4") == "a b"  # other names keep their projects


def test_a_killed_writes_temp_file_is_cleaned_by_the_next_write(tmp_path):
    import os
    import time

    from kfstudio.io.atomic import STALE_SECONDS, write_text_atomic

    out = tmp_path / "det.json"
    stale = tmp_path / ".det.json.ab12cd_3.json"
    fresh = tmp_path / ".det.json.zz12cd_3.json"
    other = tmp_path / ".det.json.keep.json"  # not a temp file's name: never touched
    for p in (stale, fresh, other):
        p.write_text("partial")
    old = time.time() - STALE_SECONDS - 10
    os.utime(stale, (old, old))
    os.utime(other, (old, old))
    write_text_atomic(out, "{}")
    assert out.read_text() == "{}" and not stale.exists() and fresh.exists() and other.exists()
