"""Your own skeleton and other tools' formats: truths with other joint names, a non-person
skeleton end to end, imports of COCO, CVAT, DeepLabCut and OpenPose, and DLC's CSV out."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kfstudio.cli import main
from kfstudio.io.library import read_library
from kfstudio.io.poses import (
    PosesFormatError,
    map_joints,
    name_key,
    read_poses,
    to_track,
    track_to_dlc,
)
from kfstudio.io.skeleton import read_skeleton, skeleton_from_spec, write_skeleton
from kfstudio.io.track import read_track
from kfstudio.io.truth import Truth, read_truth, write_truth
from kfstudio.model import PROVENANCE, Skeleton

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
PENN = ("head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
        "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
        "right_ankle")
JHMDB = ("neck", "belly", "face", "right_shoulder", "left_shoulder", "right_hip", "left_hip",
         "right_elbow", "left_elbow", "right_knee", "left_knee", "right_wrist", "left_wrist",
         "right_ankle", "left_ankle")
PERSON_OF = {"face": "head", "belly": None}


def _person_name(name: str) -> str | None:
    if name in PERSON_OF:
        return PERSON_OF[name]
    return name.replace("right_", "r_").replace("left_", "l_")


def _renamed_truth(tmp_path, names, name="t.json") -> Path:
    """The sample's truth under another tool's joint names (``belly``: mid-hip)."""
    truth = read_truth(SAMPLE / "truth.json")
    sk = Skeleton.person()
    cols = []
    for n in names:
        p = _person_name(n)
        if p is None:
            hips = truth.joints[:, [sk.index("r_hip"), sk.index("l_hip")]].mean(axis=1)
            cols.append(hips)
        else:
            cols.append(truth.joints[:, sk.index(p)])
    joints = np.stack(cols, axis=1)
    out = Truth(truth.fps, truth.width, truth.height, tuple(names), (), joints, truth.boxes,
                truth.events)
    write_truth(tmp_path / name, out)
    return tmp_path / name


def test_names_are_matched_across_conventions():
    assert name_key("RShoulder") == name_key("right_shoulder") == name_key("r_shoulder") \
        == name_key("R Shoulder") == "rshoulder"
    assert name_key("LBigToe") == "lbigtoe"
    idx, notes = map_joints(Skeleton.person().joints, JHMDB, {"head": "face"})
    assert idx[0] == JHMDB.index("face") and idx[1] == JHMDB.index("neck")
    assert all(i >= 0 for i in idx) and "belly" in notes[0]
    idx, notes = map_joints(Skeleton.person().joints, PENN)
    assert idx[1] == -1 and "neck" in notes[0] and sum(i >= 0 for i in idx) == 13
    with pytest.raises(ValueError, match="not joints of the skeleton"):
        map_joints(Skeleton.person().joints, PENN, {"nose": "head"})


@pytest.mark.parametrize("names, jmap, missing", [(PENN, None, "neck"),
                                                  (JHMDB, "head=face", None)])
def test_library_make_from_13_and_15_joint_truths(tmp_path, capsys, names, jmap, missing):
    path = _renamed_truth(tmp_path, names)
    args = ["library", "make", str(SAMPLE / "video.mp4"), "--truth", str(path),
            "--keyframe", "start:38:upper", "--out", str(tmp_path / "l.kfl")]
    assert main(args + (["--joint-map", jmap] if jmap else [])) == 0
    out = capsys.readouterr().out
    k = read_library(tmp_path / "l.kfl").keyframes[0]
    truth = read_truth(SAMPLE / "truth.json")
    sk = Skeleton.person()
    for j, name in enumerate(sk.joints):
        if name == missing:
            assert k.joints[j, 2] == 0 and f"not visible: {missing}" in out
        else:
            np.testing.assert_allclose(k.joints[j, :2], truth.joints[38, j, :2])
    if jmap:
        assert "ignored: belly" in out


def _racket_skeleton() -> Skeleton:
    """The person with the racket's head and butt, as a user defines it (by names)."""
    p = Skeleton.person()
    spec = {"joints": [*p.joints, "racket_butt", "racket_head"],
            "edges": [[p.joints[a], p.joints[b]] for a, b in p.edges]
            + [["r_wrist", "racket_butt"], ["racket_butt", "racket_head"]],
            "parents": {**{p.joints[j]: p.joints[q] for j, q in enumerate(p.parents) if q >= 0},
                        "racket_butt": "r_wrist", "racket_head": "racket_butt"},
            "upper": [*[p.joints[j] for j in p.upper], "racket_butt", "racket_head"],
            "lower": [p.joints[j] for j in p.lower],
            "mirror": {"l_wrist": "r_wrist", "l_elbow": "r_elbow", "l_shoulder": "r_shoulder",
                       "l_hip": "r_hip", "l_knee": "r_knee", "l_ankle": "r_ankle"}}
    return skeleton_from_spec(spec)


def test_skeleton_files_round_trip_and_refuse_mistakes(tmp_path):
    sk = _racket_skeleton()
    write_skeleton(tmp_path / "s.json", sk)
    assert read_skeleton(tmp_path / "s.json") == sk
    animal = skeleton_from_spec({"joints": ["snout", "neck", "tail", "fl", "fr", "hl", "hr"],
                                 "edges": [["snout", "neck"], ["neck", "tail"], ["neck", "fl"],
                                           ["neck", "fr"], ["tail", "hl"], ["tail", "hr"]]})
    assert animal.parents == (-1, 0, 1, 1, 1, 2, 2) and animal.lower == ()
    with pytest.raises(ValueError, match="'paw', which is not one of the joints"):
        skeleton_from_spec({"joints": ["a", "b"], "edges": [["a", "paw"]]})
    with pytest.raises(ValueError, match="cycle"):
        skeleton_from_spec({"joints": ["a", "b"], "parents": {"a": "b", "b": "a"}})


def test_a_racket_skeleton_runs_end_to_end_through_every_export_and_import(tmp_path):
    sk = _racket_skeleton()
    write_skeleton(tmp_path / "racket.json", sk)
    truth = read_truth(SAMPLE / "truth.json")
    person = Skeleton.person()
    wrist = truth.joints[:, person.index("r_wrist")]
    elbow = truth.joints[:, person.index("r_elbow")]
    butt, head = wrist.copy(), wrist.copy()
    butt[:, :2] = wrist[:, :2] + 0.2 * (wrist[:, :2] - elbow[:, :2])
    head[:, :2] = wrist[:, :2] + 1.5 * (wrist[:, :2] - elbow[:, :2])
    joints = np.concatenate([truth.joints, butt[:, None], head[:, None]], axis=1)
    write_truth(tmp_path / "truth.json", Truth(truth.fps, truth.width, truth.height,
                                               sk.joints, sk.edges, joints, truth.boxes))
    from kfstudio.evaluation.cases import trimmed

    video, _ = trimmed(SAMPLE, tmp_path / "clip", 60)
    lib, kft = tmp_path / "racket.kfl", tmp_path / "racket.kft"
    assert main(["library", "make", str(video), "--truth", str(tmp_path / "truth.json"),
                 "--skeleton", str(tmp_path / "racket.json"), "--keyframe", "a:38:upper",
                 "--keyframe", "b:50:upper", "--out", str(lib)]) == 0
    assert read_library(lib).skeleton == sk
    assert main(["track", str(video), "--library", str(lib), "--out", str(kft),
                 "--workers", "1", "--cache", str(tmp_path / "cache")]) == 0
    track = read_track(kft)
    assert track.skeleton == sk and track.joints.shape == (60, 16, 4)
    matched = track.provenance[:, 14] == PROVENANCE.index("matched")
    assert matched.sum() > 30  # the racket's butt is transferred and smoothed like a joint
    wrist = sk.index("r_wrist")

    def err(j):
        return np.median(np.hypot(*(track.joints[matched, j, :2] - joints[:60][matched, j,
                                                                                :2]).T))

    assert err(14) < 2 * err(wrist) + 10, (err(14), err(wrist))
    for fmt, suffix in (("coco", ".json"), ("cvat", ".xml"), ("csv", ".csv"),
                        ("dlc", ".csv")):
        out = tmp_path / f"export-{fmt}{suffix}"
        assert main(["export", str(kft), "--format", fmt, "--out", str(out)]) == 0
        if fmt == "csv":
            continue
        back = to_track(read_poses(out, fmt, n_frames=60), sk)
        seen = track.joints[:, :, 2] > 0
        np.testing.assert_allclose(back.joints[..., :2][seen], track.joints[..., :2][seen],
                                   atol=0.01)
        assert ((back.provenance > 0) == seen).all(), fmt


def test_dlc_layout_reads_with_pandas(tmp_path):
    pd = pytest.importorskip("pandas")
    sk = Skeleton.person()
    rng = np.random.default_rng(0)
    joints = np.concatenate([rng.uniform(0, 300, (5, 14, 2)), np.ones((5, 14, 1)),
                             rng.uniform(0.5, 1, (5, 14, 1))], axis=2).astype(np.float32)
    prov = np.full((5, 14), 2, np.uint8)
    prov[2, 3] = 0
    from kfstudio.model import Track

    t = Track(sk, 25.0, "v.mp4", (), (), np.zeros((5, 0), np.int32), np.zeros((5, 0)),
              joints, prov)
    (tmp_path / "p.csv").write_text(track_to_dlc(t))
    df = pd.read_csv(tmp_path / "p.csv", header=[0, 1, 2], index_col=0)
    assert list(df.columns.names) == ["scorer", "bodyparts", "coords"]
    assert df[("kfstudio", "r_wrist", "x")].tolist() == pytest.approx(joints[:, 6, 0],
                                                                        abs=1e-3)
    assert np.isnan(df[("kfstudio", "l_shoulder", "likelihood")][2])
    assert df.index.tolist() == [0, 1, 2, 3, 4]


def test_openpose_folders_read_with_the_model_named(tmp_path):
    folder = tmp_path / "op"
    folder.mkdir()
    for f in range(3):
        kp = np.zeros((25, 3))
        kp[:, 0], kp[:, 1], kp[:, 2] = np.arange(25) + f, 2 * np.arange(25), 0.9
        kp[4, 2] = 0.05  # RWrist too unsure: not visible
        other = np.zeros((25, 3)) + 0.01
        doc = {"version": 1.3, "people": [{"pose_keypoints_2d": other.ravel().tolist()},
                                          {"pose_keypoints_2d": kp.ravel().tolist()}]}
        (folder / f"clip_{f:012d}_keypoints.json").write_text(json.dumps(doc))
    poses = read_poses(folder, "openpose")
    assert poses.names[4] == "RWrist" and poses.n_frames == 3
    assert poses.joints[2, 0, 0] == 2 and poses.joints[0, 4, 2] == 0  # the confident person
    t = to_track(poses, Skeleton.person())
    assert t.provenance[0, Skeleton.person().index("r_wrist")] == 0
    assert t.joints[1, Skeleton.person().index("l_wrist"), 0] == 7 + 1
    with pytest.raises(PosesFormatError, match="keypoints are not 18"):
        read_poses(folder, "openpose", openpose_model="coco18")


@pytest.mark.parametrize("text, fmt, message", [
    ("{", "coco", "not valid JSON"),
    ('{"categories": []}', "coco", "no category with keypoints"),
    ("<annotations><meta/></annotations>", "cvat", "no skeleton label"),
    ('<!DOCTYPE x [<!ENTITY a "b">]><annotations/>', "cvat", "DOCTYPE"),
    ("a,b\n1,2\n", "dlc", "not a DeepLabCut CSV"),
    ("scorer,s,s\nbodyparts,a,a\ncoords,x,y\n0,1e999,2\n", "dlc", "not finite|coordinate"),
])
def test_bad_pose_files_say_what_is_wrong(tmp_path, text, fmt, message):
    path = tmp_path / ("f.xml" if fmt == "cvat" else "f.csv" if fmt == "dlc" else "f.json")
    path.write_text(text)
    with pytest.raises(PosesFormatError, match=message):
        read_poses(path, fmt)


def test_cli_import_then_review_provenance(tmp_path, capsys):
    sk = Skeleton.person()
    truth = read_truth(SAMPLE / "truth.json")
    from kfstudio.evaluation.cases import trimmed
    from kfstudio.io.export import track_to_coco
    from kfstudio.model import Track

    video, _ = trimmed(SAMPLE, tmp_path / "clip", 20)
    j = np.concatenate([truth.joints[:20, :, :2], np.ones((20, 14, 2))], axis=2)
    t = Track(sk, 25.0, "v", (), (), np.zeros((20, 0), np.int32), np.zeros((20, 0)),
              j.astype(np.float32), np.full((20, 14), 3, np.uint8))
    coco = track_to_coco(t, 480, 360)
    for c in coco["categories"]:  # another tool's names for the same joints
        c["keypoints"] = [n.replace("r_", "right_").replace("l_", "left_") for n in
                          c["keypoints"]]
    (tmp_path / "labels.json").write_text(json.dumps(coco))
    assert main(["import", str(tmp_path / "labels.json"), "--video", str(video), "--out",
                 str(tmp_path / "i.kft")]) == 0
    assert "20 of 20 frames" in capsys.readouterr().out
    back = read_track(tmp_path / "i.kft")
    assert (back.provenance == PROVENANCE.index("imported")).all()
    np.testing.assert_allclose(back.joints[..., :2], j[..., :2], atol=1e-3)


def test_an_imported_track_is_reviewed_corrected_and_promoted_in_the_studio(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.evaluation.cases import trimmed
    from kfstudio.io.track import write_track
    from kfstudio.model import Track
    from kfstudio.studio.serve import start

    sk = Skeleton.person()
    truth = read_truth(SAMPLE / "truth.json")
    video, _ = trimmed(SAMPLE, tmp_path / "clip", 30)
    j = np.concatenate([truth.joints[:30, :, :2], np.ones((30, 14, 2))], axis=2)
    poses_track = to_track(read_poses(_coco_of(tmp_path, Track(
        sk, 25.0, "v", (), (), np.zeros((30, 0), np.int32), np.zeros((30, 0)),
        j.astype(np.float32), np.full((30, 14), 3, np.uint8))), "coco"), sk)
    write_track(tmp_path / "i.kft", poses_track)
    server, st = start([str(video)], project=tmp_path / "p", port=0, workers=1,
                       track=str(tmp_path / "i.kft"))
    try:
        joints, prov = st.frame_joints(12)
        assert set(prov) == {"imported"}
        np.testing.assert_allclose(joints[:, :2], truth.joints[12, :, :2], atol=1e-3)
        st.go(12)
        st.gui.joint.value = "r_wrist"
        st.click_pixel((40.0, 50.0))  # a correction of the imported joint
        assert st.frame_joints(12)[1][6] == "user"
        st.promote()  # the reviewed frame becomes a key frame
        spec = st.session.keyframe_at(12)
        assert spec is not None and spec["joints"][6][:2] == [40.0, 50.0]
    finally:
        st.close()
        if st.job is not None:
            st.job.join(timeout=60)  # promoting started a matcher run; let it wind down
        server.stop()


def _coco_of(tmp_path, track) -> Path:
    from kfstudio.io.export import track_to_coco

    (tmp_path / "coco.json").write_text(json.dumps(track_to_coco(track, 480, 360)))
    return tmp_path / "coco.json"


def test_points_added_in_the_studio_reach_the_library_and_the_track(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.evaluation.cases import trimmed
    from kfstudio.io.library import read_library
    from kfstudio.studio.serve import start

    video, _ = trimmed(SAMPLE, tmp_path / "clip", 40)
    truth = read_truth(SAMPLE / "truth.json")
    server, st = start([str(video)], project=tmp_path / "p", port=0, workers=1,
                       level="transfer")
    try:
        st.session.edit("add_keyframe", frame=20, name="a", half="upper",
                        joints=truth.joints[20].tolist())
        st.go(20)
        st.gui.joint.value = "r_wrist"
        st.gui.point_name.value = "racket_head"
        st.session.edit("add_joint", name="racket_head", parent="r_wrist")
        assert len(st.joint_nodes) == 15 and "racket_head" in st.gui.joint.options
        st.gui.joint.value = "racket_head"
        st.click_pixel((250.0, 60.0))  # place the new point on the key frame
        assert st.session.spec("a")["joints"][14][:2] == [250.0, 60.0]
        (tmp_path / "lib.kfl").write_bytes(st.library_bytes())
        lib = read_library(tmp_path / "lib.kfl")
        assert lib.skeleton.joints[-1] == "racket_head" and lib.keyframes[0].joints[14, 2] > 0
        st.run_matcher().join()
        assert st.result is not None and st.result.joints.shape == (40, 15, 4)
        out = tmp_path / "t.csv"
        out.write_bytes(st.track_bytes("dlc"))
        back = read_poses(out, "dlc")
        assert back.names[-1] == "racket_head"
    finally:
        st.close()
        server.stop()


COCO_HEAD = ('{"categories": [{"id": 1, "name": "person", "keypoints": ["a", "b"]}], '
             '"images": [{"id": 1, "frame_index": FRAME}], "annotations": [{"id": 1, '
             '"image_id": 1, "category_id": 1, "keypoints": [KP, 2, 2, 3, 4, 2]}]}')


@pytest.mark.parametrize("text, fmt, message", [
    # a frame number far beyond any video: refused before an array is allocated
    (COCO_HEAD.replace("FRAME", "1000000000").replace("KP", "1"), "coco", "frame joints"),
    ("scorer,s,s\nbodyparts,a,a\ncoords,x,y\n999999999,1,2\n", "dlc", "frame joints"),
    # a keypoint no video has (it became inf in float32 and the track could not be exported)
    (COCO_HEAD.replace("FRAME", "0").replace("KP", "1e39"), "coco", "beyond"),
    # a CVAT label without its <name>
    ("<annotations><meta><task><labels><label><type>skeleton</type></label><label><type>"
     "points</type></label></labels></task></meta></annotations>", "cvat", "skeleton|name"),
])
def test_pose_files_that_would_grow_or_break_say_what_is_wrong(tmp_path, text, fmt, message):
    import tracemalloc

    path = tmp_path / ("f.xml" if fmt == "cvat" else "f.csv" if fmt == "dlc" else "f.json")
    path.write_text(text)
    tracemalloc.start()
    with pytest.raises(PosesFormatError, match=message):
        read_poses(path, fmt)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50 * 2**20


def test_frames_beyond_the_video_are_left_out_with_a_note(tmp_path):
    path = tmp_path / "f.json"
    path.write_text(COCO_HEAD.replace("FRAME", "40").replace("KP", "1"))
    poses = read_poses(path, "coco", n_frames=10)
    assert poses.n_frames == 10 and any("outside the video" in n for n in poses.notes)


@pytest.mark.parametrize("doc", [
    {"joints": ["a", "b"], "edges": [[["a"], "b"]]},
    {"joints": ["a", "b"], "parents": {"b": ["a"]}},
    {"joints": ["a", "b"], "upper": "ab"},
    {"joints": ["a", "b"], "upper": [["a"]]},
    {"joints": ["a", "b"], "mirror": ["a", "b"]},
    {"joints": ["a", "b"], "mirror": {"a": {}}},
    ["a", "b"],
    "skeleton",
])
def test_any_malformed_skeleton_is_a_format_error(tmp_path, doc):
    from kfstudio.cli import main
    from kfstudio.io.skeleton import SkeletonFormatError, read_skeleton, skeleton_from_spec

    with pytest.raises(ValueError):
        skeleton_from_spec(doc)
    if isinstance(doc, dict):
        path = tmp_path / "s.json"
        path.write_text(json.dumps({"format": "kfstudio-skeleton", "format_version": 1, **doc}))
        with pytest.raises(SkeletonFormatError):
            read_skeleton(path)
        assert main(["library", "make", "v.mp4", "--truth", "t.json", "--skeleton", str(path),
                     "--keyframe", "a:0:upper", "--out", str(tmp_path / "x.kfl")]) == 2
