"""Adapting another person's library to a video (kfstudio.adapt): the ordered frame choice
against brute force, the plan, the studio's edit and the CLI."""

from __future__ import annotations

from itertools import pairwise
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from kfstudio.adapt import adapt_plan, ordered_frames, ordered_frames_reference, strokes
from kfstudio.io import open_video, write_video
from kfstudio.io.library import read_library
from kfstudio.model import PROVENANCE, Track

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


@pytest.mark.parametrize("seed", range(30))
def test_ordered_frames_is_the_best_increasing_choice(seed):
    rng = np.random.default_rng(seed)
    n, k, gap = int(rng.integers(6, 13)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
    cost = rng.random((n, k))
    if seed % 5 == 0:
        cost[rng.random((n, k)) < 0.2] = np.inf  # frames without a look
    if n < 1 + (k - 1) * gap:
        with pytest.raises(ValueError, match="need"):
            ordered_frames(cost, gap)
        return
    got, want = ordered_frames(cost, gap), ordered_frames_reference(cost, gap)
    total = lambda fs: sum(np.nan_to_num(cost, posinf=1e12)[f, i]  # noqa: E731
                           for i, f in enumerate(fs))
    assert total(got) == pytest.approx(total(want))
    assert all(b - a >= gap for a, b in pairwise(got))


def test_the_plan_keeps_each_strokes_order_and_takes_the_tracked_joints():
    lib = read_library(SAMPLE / "library.kfl")
    groups = strokes(lib)
    assert all(len({k.half for k in g}) == 1 for g in groups)
    assert all([k.frame for k in g] == sorted(k.frame for k in g) for g in groups)
    n, kk, j = 60, len(lib.keyframes), len(lib.skeleton.joints)
    look = np.full((n, kk), 0.5)
    names = [k.name for k in lib.keyframes]
    wanted = {}
    for g in groups:  # each key frame looks most like frame 10 + 12 x its place
        for i, k in enumerate(g):
            wanted[k.name] = 10 + 12 * i
            look[wanted[k.name], names.index(k.name)] = 0.1
    joints = np.random.default_rng(1).random((n, j, 4)).astype(np.float32) * 100
    joints[:, 3, 2] = 0  # a joint not seen stays not visible
    t = Track(lib.skeleton, 25.0, "v.mp4", tuple(names), ("upper", "lower"),
              np.zeros((n, 2), np.int32), np.zeros((n, kk), np.float32), joints,
              np.ones((n, j), np.uint8))
    plan = adapt_plan(SimpleNamespace(appearance=look), lib, t)
    assert [p["name"] for p in plan] == [k.name for k in lib.keyframes if not k.mirrored]
    for p in plan:
        assert p["frame"] == wanted[p["name"]] and p["look"] == pytest.approx(0.1)
        assert np.allclose(p["joints"][:, :2], joints[p["frame"], :, :2])
        assert p["joints"][3, 2] == 0 and p["joints"][0, 2] == 1
    with pytest.raises(ValueError, match="look"):
        adapt_plan(SimpleNamespace(appearance=None), lib, t)


def _short(tmp_path, n):
    short = tmp_path / "short.mp4"
    with open_video(SAMPLE / "video.mp4") as v:
        write_video(short, (v[i] for i in range(n)), v.fps, v.size)
    return short


def test_the_studio_adapts_imported_key_frames_as_one_undo_step(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.studio.serve import start

    short = _short(tmp_path, 40)
    server, st = start([str(short)], project=tmp_path / "p", port=0, workers=1,
                       library=str(SAMPLE / "library.kfl"))
    said = []
    st.notify = lambda title, body, *a, **k: said.append((title, body))
    try:
        with pytest.raises(ValueError, match="run the matcher first"):
            st.adapt_library()
        lib = st.library
        names = [k.name for k in lib.keyframes]
        n, j = 40, len(lib.skeleton.joints)
        look = np.full((n, len(names)), 0.5)
        joints = np.full((n, j, 4), 1.0, np.float32)
        joints[:, :, 0] = np.arange(n)[:, None] + 100  # x tells the frame
        st.result = Track(lib.skeleton, 25.0, str(short), tuple(names), ("upper", "lower"),
                          np.zeros((n, 2), np.int32), np.ones((n, len(names)), np.float32),
                          joints, np.full((n, j), PROVENANCE.index("matched"), np.uint8))
        st.analysis = SimpleNamespace(appearance=look, video=str(short))
        st.redraw = lambda *a, **k: None  # the stand-in run has nothing to draw
        st.adapt_library()
        specs = st.session.keyframe_specs()
        assert [k["name"] for k in specs] == names  # the same names, this video's now
        for k in specs:
            assert not k.get("imported") and 0 <= k["frame"] < n
            assert k["joints"][0][0] == k["frame"] + 100  # the run's joints at that frame
            assert k["unconfirmed"] == list(range(j))
        assert said[-1][0] == "Library adapted"
        st.session.undo()
        assert all(k.get("imported") for k in st.session.keyframe_specs())
        st.session.redo()
        with pytest.raises(ValueError, match="this video's already"):
            st.adapt_library()
        st.session.edit("remove_keyframe", name=names[0])
        with pytest.raises(ValueError, match="changed since the last run"):
            st.adapt_library()
    finally:
        st.close()
        server.stop()


def test_library_adapt_on_the_command_line(tmp_path, capsys):
    from kfstudio.cli import main

    short = _short(tmp_path, 30)
    out = tmp_path / "own.kfl"
    assert main(["library", "adapt", str(short), "--library", str(SAMPLE / "library.kfl"),
                 "--out", str(out), "--workers", "1", "--cache", str(tmp_path / "cache")]) == 0
    assert "check them" in capsys.readouterr().out
    lib, given = read_library(out), read_library(SAMPLE / "library.kfl")
    assert [k.name for k in lib.keyframes] == [k.name for k in given.keyframes]
    assert {k.source for k in lib.keyframes} == {"short.mp4"}
    for g in strokes(lib):
        frames = [k.frame for k in g]
        assert frames == sorted(frames) and all(0 <= f < 30 for f in frames)
