"""The studio's Session without a browser: edits, undo, autosave, reload."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from kfstudio.io import open_video, read_truth
from kfstudio.studio.session import ProjectFormatError, Session

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
VIDEO = SAMPLE / "video.mp4"


@pytest.fixture()
def session(tmp_path):
    s = Session(VIDEO, tmp_path / "proj")
    yield s
    s.close()


def test_edits_undo_and_redo(session):
    session.edit("add_keyframe", frame=38, name="start", half="upper")
    session.edit("set_joint", name="start", joint=0, x=10, y=20)
    session.edit("set_joint", name="start", joint=0, x=11, y=21)
    assert session.spec("start")["joints"][0] == [11, 21, 1]
    session.undo()
    assert session.spec("start")["joints"][0] == [10, 20, 1]
    session.redo()
    assert session.spec("start")["joints"][0] == [11, 21, 1]
    session.undo()
    session.undo()
    session.undo()
    assert session.keyframe_specs() == []
    session.undo()  # nothing left: no error
    session.redo()
    assert session.spec("start")


def test_a_drag_is_one_undo_step(session):
    session.edit("add_keyframe", frame=5, name="k", half="upper")
    for x in range(10):
        session.drag("set_joint", name="k", joint=3, x=float(x), y=1.0)
    session.end_drag("set_joint", name="k", joint=3, x=42.0, y=1.0)
    assert session.spec("k")["joints"][3][0] == 42.0
    session.undo()
    assert session.spec("k")["joints"][3] == [0.0, 0.0, 0.0]


def test_bad_edits_name_the_problem_and_change_nothing(session):
    with pytest.raises(ValueError, match="unknown edit"):
        session.edit("explode")
    with pytest.raises(ValueError, match="half must be one of"):
        session.edit("add_keyframe", frame=1, name="x", half="middle")
    session.edit("add_keyframe", frame=1, name="x", half="upper")
    with pytest.raises(ValueError, match="at least 3 vertices"):
        session.edit("close_silhouette", name="x")
    with pytest.raises(ValueError, match="too small"):
        session.edit("set_box", name="x", box=[0, 0, 1, 1])
    with pytest.raises(ValueError, match="no key frame"):
        session.edit("set_joint", name="nope", joint=0, x=1, y=1)
    assert len(session.undo_stack) == 1


def test_a_drawn_region_anchors_the_region_tracker(session, tmp_path):
    from kfstudio.analysis import analyse
    from kfstudio.io.library import read_library
    from kfstudio.track.pipeline import PipelineOptions

    session.edit("set_region", frame=5, box=[100, 40, 260, 330])
    assert session.regions() == {5: [100.0, 40.0, 260.0, 330.0]}
    with pytest.raises(ValueError, match="too small"):
        session.edit("set_region", frame=6, box=[10, 10, 11, 11])
    session.undo()
    assert session.regions() == {}
    session.redo()
    again = Session(VIDEO, session.project)  # journaled and restored
    assert again.regions() == {5: [100.0, 40.0, 260.0, 330.0]}
    again.close()
    trimmed = tmp_path / "short.mp4"
    from kfstudio.io import write_video

    with open_video(VIDEO) as v:
        write_video(trimmed, (v[i] for i in range(12)), v.fps, v.size)
    lib = read_library(SAMPLE / "library.kfl")
    a = analyse(trimmed, lib, PipelineOptions(prune=False), user_regions=session.regions())
    assert a.regions.source_names()[5] == "user"
    np.testing.assert_allclose(a.boxes[5], [100, 40, 260, 330], atol=0.02)


def test_a_killed_process_loses_nothing_journaled(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=38, name="start", half="upper")
    s.edit("correct_joint", frame=100, joint=6, x=5.5, y=6.5)
    s.snapshot()
    s.edit("set_joint", name="start", joint=1, x=3, y=4)
    s._journal.flush()  # no close(): as if the process were killed here
    with open(tmp_path / "p" / "journal.jsonl", "a") as fh:
        fh.write('{"seq": 99, "op": "set_jo')  # a line cut short by the crash
    s._journal.close()
    again = Session(VIDEO, tmp_path / "p")
    assert again.spec("start")["joints"][1] == [3.0, 4.0, 1.0]
    assert again.corrections() == {100: {6: [5.5, 6.5, 1.0]}}
    again.undo()  # undo history survives too
    assert again.spec("start")["joints"][1] == [0.0, 0.0, 0.0]
    again.close()
    third = Session(VIDEO, tmp_path / "p")
    assert third.spec("start")["joints"][1] == [0.0, 0.0, 0.0]
    third.close()


def test_newer_or_broken_projects_are_refused(tmp_path):
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "project.json").write_text(json.dumps(
        {"format": "kfstudio-project", "format_version": 7, "seq": 0, "state": {}}))
    with pytest.raises(ProjectFormatError, match="newer kfstudio"):
        Session(VIDEO, tmp_path / "p")
    (tmp_path / "p" / "project.json").write_text("{")
    with pytest.raises(ProjectFormatError, match="not valid JSON"):
        Session(VIDEO, tmp_path / "p")


def test_key_frames_made_in_the_session_match_like_the_library(session):
    truth = read_truth(SAMPLE / "truth.json")
    session.edit("add_keyframe", frame=38, name="start", half="upper",
                 joints=truth.joints[38].tolist())
    with open_video(VIDEO) as video:
        lib = session.library(lambda t: video[t])
    k = lib.keyframes[0]
    assert k.name == "start" and len(k.edges) > 50 and k.frame == 38
    n = len(k.edges)
    x0, y0, x1, y1 = k.box
    session.edit("erase_edges", name="start", box=[x0, y0, x1, 0.5 * (y0 + y1)])
    with open_video(VIDEO) as video:
        erased = session.library(lambda t: video[t]).keyframes[0]
    assert 0 < len(erased.edges) < n
    p = erased.edges.points
    inside = (p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y0) & (p[:, 1] < 0.5 * (y0 + y1))
    assert not inside.any()
    # a silhouette restricts the edges to the person
    poly = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    for x, y in poly:
        session.edit("add_vertex", name="start", x=x, y=y)
    session.edit("close_silhouette", name="start")
    with open_video(VIDEO) as video:
        assert session.library(lambda t: video[t]).keyframes[0].edges


def test_an_uploaded_library_becomes_editable_key_frames(session):
    names = session.import_library((SAMPLE / "library.kfl").read_bytes())
    assert "forehand_start" in names
    assert session.keyframe_at(38)["name"] == "forehand_start"
    session.edit("set_joint", name="forehand_start", joint=0, x=200.0, y=100.0)
    with open_video(VIDEO) as video:
        lib = session.library(lambda t: video[t])
    np.testing.assert_allclose(lib.get("forehand_start").joints[0], [200, 100, 1])
    with pytest.raises(ValueError, match="not a kfstudio library"):
        session.import_library(b"not a zip")


def test_the_skeleton_is_edited_in_the_project_and_joints_follow(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=5, name="k", half="upper")
    s.edit("set_joint", name="k", joint=6, x=10.0, y=20.0)  # r_wrist
    s.edit("correct_joint", frame=9, joint=7, x=1.0, y=2.0)  # l_wrist
    s.edit("add_joint", name="racket_head", parent="r_wrist")
    sk = s.skeleton
    assert sk.joints[-1] == "racket_head" and sk.parents[-1] == sk.index("r_wrist")
    assert len(s.spec("k")["joints"]) == 15 and s.spec("k")["joints"][14] == [0.0, 0.0, 0.0]
    s.edit("set_joint", name="k", joint=14, x=30.0, y=5.0)
    s.edit("remove_joint", name="r_elbow")  # r_wrist's parent: the wrist hangs on the shoulder
    sk = s.skeleton
    assert "r_elbow" not in sk.joints and sk.parents[sk.index("r_wrist")] == sk.index(
        "r_shoulder")
    assert s.spec("k")["joints"][sk.index("r_wrist")][:2] == [10.0, 20.0]
    assert s.spec("k")["joints"][sk.index("racket_head")][:2] == [30.0, 5.0]
    assert s.corrections() == {9: {sk.index("l_wrist"): [1.0, 2.0, 1.0]}}
    s.edit("rename_joint", name="racket_head", new_name="racket tip")
    s.edit("link_joints", a="racket tip", b="l_wrist")
    assert ("racket tip" in s.skeleton.joints and
            (s.skeleton.index("racket tip"), s.skeleton.index("l_wrist")) in s.skeleton.edges)
    with pytest.raises(ValueError, match="already a joint"):
        s.edit("add_joint", name="head")
    with pytest.raises(ValueError, match="no joint named"):
        s.edit("remove_joint", name="tail")
    live = s.state
    s._journal.close()  # killed: the journal replays the skeleton edits too
    again = Session(VIDEO, s.project)
    assert again.state == live and again.skeleton == s.skeleton
    for _ in range(3):
        again.undo()
    assert "racket_head" in again.skeleton.joints and "r_elbow" in again.skeleton.joints
    again.edit("set_box", name="k", box=[100.0, 40.0, 300.0, 340.0])
    with open_video(VIDEO) as video:
        lib = again.library(lambda t: video[t])  # key frames are built on the new skeleton
    assert lib.skeleton == again.skeleton and lib.keyframes[0].joints.shape == (15, 3)
    again.close()


def test_key_frame_editing_cannot_be_mistaken(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.io import write_video
    from kfstudio.studio.serve import start

    short = tmp_path / "short.mp4"
    with open_video(VIDEO) as v:
        write_video(short, (v[i] for i in range(40)), v.fps, v.size)
    server, st = start([str(short)], project=tmp_path / "p", port=0, workers=1)
    try:
        st.go(10)
        assert st.gui.name.value == ""
        st.make_keyframe(st.gui.name.value, "upper")  # a neutral default name
        st.make_keyframe(st.gui.name.value, "lower")  # the other half at the same frame
        names = [k["name"] for k in st.session.keyframes_at(10)]
        assert names == ["upper_10", "lower_10"]
        st.go(20)
        assert st.gui.keyframes.value == "(none)" and st.current_keyframe() is None
        st.go(10)
        assert st.gui.keyframes.value == "upper_10"  # the selector follows the frame
        st.gui.keyframes.value = "lower_10"  # pick the other key frame of this frame
        assert st.current_keyframe()["name"] == "lower_10"
        st.gui.joint.value = "r_knee"
        st.click_pixel((55.0, 66.0))
        assert st.session.spec("lower_10")["joints"][10][:2] == [55.0, 66.0]
        assert st.session.spec("upper_10")["joints"][10][:2] == [0.0, 0.0]
    finally:
        st.close()
        server.stop()


def test_buttons_without_a_key_frame_say_why_and_undo_says_what_it_undid(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.studio import panels
    from kfstudio.studio.serve import start

    short = _short_clip(tmp_path, 30)
    server, st = start([str(short)], project=tmp_path / "p", port=0, workers=1)
    said = []
    st.notify = lambda title, body, *a, **k: said.append((title, body))
    try:
        st.go(5)
        for fn in (panels._delete, panels._close):
            with pytest.raises(ValueError, match="frame 5 is not a key frame"):
                fn(st)
        with pytest.raises(ValueError, match="not a key frame"):
            panels._toggle(st, st.gui)
        st.gui.name.value = "forehand_backswing"
        st.make_keyframe("forehand_backswing", "upper")
        st.go(9)  # the field still shows the last key frame's name
        st.make_keyframe(st.gui.name.value or "forehand_backswing", "upper")
        assert [k["name"] for k in st.session.keyframe_specs()] == ["forehand_backswing",
                                                                     "upper_9"]
        panels._undo(st)
        assert said[-1] == ("Undid", "add keyframe 'upper_9' at frame 9")
        panels._undo(st)
        panels._undo(st)
        assert said[-1][0] == "Nothing to undo"
        panels._undo(st, redo=True)
        assert said[-1] == ("Redid", "add keyframe 'forehand_backswing' at frame 5")
    finally:
        st.close()
        server.stop()


def test_worst_frame_keys_on_an_imported_track_say_why_they_stay(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.io.track import write_track
    from kfstudio.model import PROVENANCE, Skeleton, Track
    from kfstudio.studio.serve import start

    short = _short_clip(tmp_path, 20)
    joints = np.ones((20, 14, 4), np.float32)
    t = Track(Skeleton.person(), 25.0, str(short), (), (), np.zeros((20, 0), np.int32),
              np.zeros((20, 0), np.float32), joints,
              np.full((20, 14), PROVENANCE.index("imported"), np.uint8))
    write_track(tmp_path / "t.kft", t)
    server, st = start([str(short)], project=tmp_path / "p", port=0,
                       track=str(tmp_path / "t.kft"))
    said = []
    st.notify = lambda title, body, *a, **k: said.append(body)
    try:
        st.go(7)
        st.jump("worst-distance")
        assert st.frame == 7 and "no matching distances" in said[-1]
        st.jump("worst-confidence")
        assert st.frame == 7 and "same confidence" in said[-1]
    finally:
        st.close()
        server.stop()


def _short_clip(tmp_path, n: int):
    """The sample's first ``n`` frames as a video of their own."""
    from kfstudio.io import write_video

    short = tmp_path / "short.mp4"
    with open_video(VIDEO) as v:
        write_video(short, (v[i] for i in range(n)), v.fps, v.size)
    return short


def test_left_and_right_swapped_at_a_frame_in_one_step(tmp_path):
    """S (``Studio.swap_sides``): on a tracked frame every joint that has another side takes
    that side's place as a correction (the central joints and a side whose other side has no
    estimate stay); on a key frame its joints and its unconfirmed marks swap; each is one
    undo step, and twice is no change."""
    pytest.importorskip("viser")
    from kfstudio.io.track import write_track
    from kfstudio.model import PROVENANCE, Skeleton, Track
    from kfstudio.studio.edits import EditRefused
    from kfstudio.studio.serve import start

    sk = Skeleton.person()
    short = _short_clip(tmp_path, 12)
    joints = np.zeros((12, 14, 4), np.float32)
    joints[:, :, 0], joints[:, :, 1] = np.arange(14) * 10 + 30, 60
    joints[:, :, 2:] = 1
    prov = np.full((12, 14), PROVENANCE.index("matched"), np.uint8)
    prov[:, sk.index("l_ankle")] = PROVENANCE.index("none")  # no estimate: r_ankle stays
    t = Track(sk, 25.0, str(short), (), (), np.zeros((12, 0), np.int32),
              np.zeros((12, 0), np.float32), joints, prov)
    write_track(tmp_path / "t.kft", t)
    server, st = start([str(short)], project=tmp_path / "p", port=0,
                       track=str(tmp_path / "t.kft"))
    try:
        st.go(5)
        before, _ = st.frame_joints(5)
        st.swap_sides()
        after, shown = st.frame_joints(5)
        mirror = list(sk.mirror)
        for j in range(14):
            if j in (sk.index("r_ankle"), sk.index("l_ankle")) or mirror[j] == j:
                np.testing.assert_array_equal(after[j], before[j])
                assert shown[j] != "user"
            else:
                np.testing.assert_array_equal(after[j], before[mirror[j]])
                assert shown[j] == "user"
        assert st.session.undo() == "swap sides at frame 5"
        np.testing.assert_array_equal(st.frame_joints(5)[0], before)
        st.make_keyframe("", "upper")
        spec = st.session.spec("upper_5")
        kept = [list(v) for v in spec["joints"]]
        st.session.edit("set_joint", name="upper_5", joint=sk.index("r_wrist"), x=1.0, y=2.0)
        marks = st.session.spec("upper_5")["unconfirmed"]
        st.swap_sides()
        spec = st.session.spec("upper_5")
        assert spec["joints"][sk.index("l_wrist")] == [1.0, 2.0, 1.0]
        assert spec["unconfirmed"] == sorted(mirror[j] for j in marks)
        st.swap_sides()
        assert st.session.spec("upper_5")["unconfirmed"] == marks
        st.session.undo(), st.session.undo(), st.session.undo()
        assert [list(v) for v in st.session.spec("upper_5")["joints"]] == kept
        with pytest.raises(EditRefused, match="give the joints it shows"):
            st.session.edit("swap_sides", frame=8)
        with pytest.raises(EditRefused, match=r"\(14, 3\)"):
            st.session.edit("swap_sides", frame=8, shown=[[0, 0, 1]], seen=[True])
    finally:
        st.close()
        server.stop()


def test_a_new_key_frames_copied_joints_stay_unconfirmed_until_placed_or_confirmed(tmp_path):
    """Joints a new key frame copies from the track show as unconfirmed (rings) until the
    user places, drags, hides or confirms them; what the user corrected is confirmed."""
    pytest.importorskip("viser")
    from kfstudio.io.track import write_track
    from kfstudio.model import PROVENANCE, Skeleton, Track
    from kfstudio.studio import overlays, panels
    from kfstudio.studio.serve import start

    short = _short_clip(tmp_path, 20)
    joints = np.zeros((20, 14, 4), np.float32)
    joints[:, :, 0], joints[:, :, 1] = np.arange(14) * 10 + 30, 60
    joints[:, :, 2:] = 1
    joints[:, 13, 2] = 0  # one joint not seen: nothing to confirm there
    t = Track(Skeleton.person(), 25.0, str(short), (), (), np.zeros((20, 0), np.int32),
              np.zeros((20, 0), np.float32), joints,
              np.full((20, 14), PROVENANCE.index("imported"), np.uint8))
    write_track(tmp_path / "t.kft", t)
    server, st = start([str(short)], project=tmp_path / "p", port=0,
                       track=str(tmp_path / "t.kft"))
    try:
        st.go(7)
        st.session.edit("correct_joint", frame=7, joint=2, x=44.0, y=55.0)
        st.make_keyframe("", "upper")
        spec = st.session.spec("upper_7")
        assert spec["unconfirmed"] == [j for j in range(13) if j != 2]
        _, prov = st.frame_joints(7)
        assert prov[2] == "keyframe" and prov[0] == "unconfirmed"
        assert overlays.joint_style(prov[0]) == (overlays.PROVENANCE_COLOURS["keyframe"], True)
        ring = overlays.disk_image((60, 235, 60), hollow=True)
        assert ring[16, 16, 3] == 0 and overlays.disk_image((60, 235, 60))[16, 16, 3] == 255
        assert "12 joints copied from the track" in st._readout(7, prov)
        st.gui.joint.value = "head"
        st.click_pixel((70.0, 80.0))  # placing a joint confirms it
        assert 0 not in st.session.spec("upper_7")["unconfirmed"]
        st.gui.joint.value = "neck"
        panels._toggle(st, st.gui)  # so does hiding it
        assert 1 not in st.session.spec("upper_7")["unconfirmed"]
        st.session.edit("remove_joint", name="head")  # indices follow a removed joint
        assert st.session.spec("upper_7")["unconfirmed"] == list(range(2, 12))
        panels._confirm(st)
        assert "unconfirmed" not in st.session.spec("upper_7")
        with pytest.raises(ValueError, match="confirmed already"):
            panels._confirm(st)
        st.go(3)
        with pytest.raises(ValueError, match="not a key frame"):
            panels._confirm(st)
        st.session.undo()  # the confirmation, undone: the rings are back, and saved so
        st.session.snapshot()
        saved = json.loads((st.session.project / "project.json").read_text())
        kept = next(k for k in saved["state"]["keyframes"]
                    if k["name"] == "upper_7")["unconfirmed"]
        assert kept == list(range(2, 12))
    finally:
        st.close()
        server.stop()


def test_the_timeline_zooms_about_the_current_frame_and_follows_it(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.studio.serve import start

    short = _short_clip(tmp_path, 60)
    server, st = start([str(short)], project=tmp_path / "p", port=0, workers=1)
    try:
        st.go(30)
        st.zoom_timeline(0.5)
        assert st.window == (15, 45) and st.view.timeline.start == 15
        st.go(59)  # out of view: the window pans, its width kept
        assert st.window == (30, 60) and st.view.timeline.visible(59)
        assert len(st.view.marker(59)) == 1 and len(st.view.marker(5)) == 0
        st.zoom_timeline(None)
        assert st.window is None and st.view.timeline.shown == 60
    finally:
        st.close()
        server.stop()


def test_the_timeline_plots_the_detected_strokes_key_frames_of_its_half(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.studio.serve import start

    short = _short_clip(tmp_path, 30)
    server, st = start([str(short)], project=tmp_path / "p", port=0, workers=1,
                       library=str(SAMPLE / "library.kfl"))
    try:
        specs = st.session.keyframe_specs()
        names = [k["name"] for k in specs]
        first = next(k for k in specs if k["half"] == "upper")
        st.stroke = {"keyframe": first["name"], "stroke_score": [1.0] * 30, "depth": 0.2}
        got = st._stroke_curves(names)
        assert got["plotted"] == [i for i, k in enumerate(specs) if k["half"] == "upper"]
        assert got["depth"] == 0.2 and len(got["stroke_score"]) == 30
        st.stroke = {"keyframe": first["name"], "stroke_score": [1.0] * 5}  # another video's
        assert st._stroke_curves(names) == {}
    finally:
        st.close()
        server.stop()


def _flat_studio(tmp_path, n: int):
    """A studio on ``n`` flat 1600x900 frames, frame i of grey level 20 i."""
    pytest.importorskip("viser")
    from kfstudio.io import write_video
    from kfstudio.studio.serve import start

    big = tmp_path / "big.mp4"
    write_video(big, [np.full((900, 1600, 3), 20 * i, np.uint8) for i in range(n)], 25.0,
                (1600, 900))
    return start([str(big)], project=tmp_path / "p", port=0, workers=1)


def test_a_large_frame_is_sent_at_display_size_then_sharpened_where_it_stays(tmp_path):
    """A 1600x900 frame goes to the browser at DISPLAY_SIDE first (cheap while scrubbing),
    the full frame once it has stayed SHARPEN_S; moving on cancels the sharpening."""
    from kfstudio.studio import drawing

    server, st = _flat_studio(tmp_path, 6)
    try:
        st.go(3)
        shown = st.image_node.image
        assert shown.shape == (720, 1280, 3)
        assert abs(float(shown.mean()) - float(st.reader[3].mean())) < 2  # frame 3, resized
        time.sleep(drawing.SHARPEN_S + 0.4)
        assert st.image_node.image.shape == (900, 1600, 3)
        st.go(4)
        st.go(5)  # before frame 4 could sharpen
        time.sleep(drawing.SHARPEN_S + 0.4)
        assert st.image_node.image.shape == (900, 1600, 3)
        assert abs(float(st.image_node.image.mean()) - float(st.reader[5].mean())) < 2
    finally:
        st.close()
        server.stop()


def test_display_frames_are_read_ahead_in_order_within_their_budget(tmp_path):
    """``studio.prefetch``: every frame kept as first sent (lossy, close to the frame), none
    read while the matcher is busy, and no more than the budget."""
    import threading

    from kfstudio.io import open_video, write_video
    from kfstudio.studio.prefetch import DisplayFrames

    clip = tmp_path / "clip.mp4"
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3)).astype(np.uint8), (9, 9), 3)
    write_video(clip, [np.roll(base, 3 * i, axis=1) for i in range(12)], 25.0, (160, 120))
    half = lambda im: cv2.resize(im, (80, 60), interpolation=cv2.INTER_AREA)  # noqa: E731
    busy = threading.Event()
    busy.set()
    ahead = DisplayFrames(clip, half, busy=busy.is_set)
    try:
        time.sleep(0.4)
        assert len(ahead) == 0 and not ahead.finished.is_set()  # waits for the matcher
        busy.clear()
        assert ahead.finished.wait(10) and ahead.error is None and len(ahead) == 12
        with open_video(clip) as v:
            for t in (0, 5, 11):
                got = ahead.get(t)
                assert got.shape == (60, 80, 3)
                assert np.abs(got.astype(int) - half(v[t]).astype(int)).mean() < 4
        assert ahead.get(12) is None
    finally:
        ahead.close()
    one = len(cv2.imencode(".jpg", half(base))[1])
    small = DisplayFrames(clip, half, budget=int(3.5 * one))
    try:
        assert small.finished.wait(10) and 1 <= len(small) <= 4 and small.bytes <= 3.5 * one
        assert small.get(len(small)) is None  # the rest is decoded as before
    finally:
        small.close()


def test_a_jump_to_a_frame_read_ahead_decodes_nothing_until_it_sharpens(tmp_path):
    """The studio shows a frame read ahead without its reader; the exact frame follows once
    the frame has stayed; an overlay that looks at the pixels reads the frame itself."""
    from kfstudio.studio import drawing

    server, st = _flat_studio(tmp_path, 8)
    try:
        assert st.prefetched.finished.wait(20) and len(st.prefetched) == 8
        reads = []
        real = type(st.reader).__getitem__
        st.reader.__class__ = type("Counted", (type(st.reader),), {
            "__getitem__": lambda self, t: reads.append(t) or real(self, t)})
        st.go(6)
        assert reads == [] and st.image_node.image.shape == (720, 1280, 3)
        assert abs(float(st.image_node.image.mean()) - 120) < 3
        time.sleep(drawing.SHARPEN_S + 0.4)
        assert reads == [6] and st.image_node.image.shape == (900, 1600, 3)
        st.gui.show_edges.value = True
        reads.clear()
        st.go(2)
        assert 2 in reads
    finally:
        st.close()
        server.stop()


def test_the_studio_reads_the_stroke_off_the_track_only_where_no_key_frame_agrees(
        monkeypatch):
    """studio.matcher_job.strokes_found: the curves' detections where they stand; the
    track's motion where every minimum was refused (no key frame agrees: another person's
    library) and the library fits by look; never on a first pass or where it does not fit."""
    from types import SimpleNamespace

    from kfstudio.studio import matcher_job

    curves = {"keyframe": "top", "detections": [], "rejected": [{"frame": 3}]}
    motion = {"keyframe": "top", "by": "motion", "detections": [{"frame": 5}]}
    monkeypatch.setattr(matcher_job, "detect", lambda a, lib: dict(curves))
    monkeypatch.setattr(matcher_job, "detect_by_motion", lambda a, lib, t, k: motion)

    def run(verdict, **meta):
        result = SimpleNamespace(meta={"fit": {"verdict": verdict}, **meta})
        return matcher_job.strokes_found(None, result, None)

    assert run("fits") is motion and run("fits in part") is motion
    assert run("does not fit")["detections"] == []
    assert run("fits", preview={"every": 16})["detections"] == []
    curves["detections"] = [{"frame": 3}]
    assert run("fits")["detections"] == [{"frame": 3}]

    def one_key_frame(*args):
        raise ValueError("a stroke of one key frame")

    curves["detections"] = []
    monkeypatch.setattr(matcher_job, "detect_by_motion", one_key_frame)
    assert run("fits")["rejected"] == [{"frame": 3}]
