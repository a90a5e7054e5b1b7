"""The field's format library through sleap-io: kfstudio -> file -> sleap-io -> kfstudio
round trips for every format they share, a SLEAP file sleap-io made (a custom skeleton, two
instances) imported and exported back, DeepLabCut .h5, and which of kfstudio's own files
sleap-io reads."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

sio = pytest.importorskip("sleap_io", reason="sleap-io is absent (pip install "
                                               "'kfstudio[formats]')")

from kfstudio.io.poses import PosesFormatError, read_poses, to_track  # noqa: E402
from kfstudio.model import PROVENANCE, Skeleton, Track  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def _track(n: int = 12, seed: int = 0) -> Track:
    sk = Skeleton.person()
    rng = np.random.default_rng(seed)
    j = len(sk.joints)
    joints = np.zeros((n, j, 4), np.float32)
    joints[..., :2] = rng.uniform(0, 300, (n, j, 2)).round(3)
    joints[..., 2] = rng.random((n, j)) > 0.15
    joints[..., 3] = np.where(joints[..., 2] > 0, rng.uniform(0.2, 1, (n, j)), 0)
    prov = np.where(joints[..., 2] > 0, PROVENANCE.index("matched"), 0).astype(np.uint8)
    prov[3] = np.where(joints[3, :, 2] > 0, PROVENANCE.index("keyframe"), 0)  # a user frame
    joints[3, :, 3] = joints[3, :, 2]
    return Track(sk, 25.0, str(SAMPLE / "video.mp4"), (), (), np.zeros((n, 0), np.int32),
                 np.zeros((n, 0), np.float32), joints, prov, {"width": 480, "height": 360})


@pytest.mark.parametrize("fmt, name", [("slp", "t.slp"), ("nwb", "t.nwb"),
                                       ("labelstudio", "t.json")])
def test_round_trip_through_sleap_io(tmp_path, fmt, name):
    from kfstudio.io.export import export_track

    t = _track()
    out = tmp_path / name
    export_track(t, fmt, out, 480, 360)
    with warnings.catch_warnings():  # pynwb's deprecations of its own fields
        warnings.simplefilter("ignore", DeprecationWarning)
        labels = sio.load_file(str(out)) if fmt != "labelstudio" else sio.load_labelstudio(
            str(out), skeleton=list(t.skeleton.joints))
    assert labels.skeletons[0].node_names == list(t.skeleton.joints)
    if fmt != "labelstudio":  # Label Studio has no video to open
        assert Path(labels.videos[0].filename).name == "video.mp4"
        assert labels.videos[0].shape[0] == 750  # the video opens with every frame
    back = read_poses(out, fmt if fmt == "labelstudio" else "auto", n_frames=t.n_frames)
    again = to_track(back, t.skeleton)
    seen = t.joints[..., 2] > 0
    np.testing.assert_array_equal(again.joints[..., 2] > 0, seen)
    np.testing.assert_allclose(again.joints[..., :2][seen], t.joints[..., :2][seen], atol=0.01)
    if fmt == "slp":  # the confidences too, where the format keeps them
        matched = seen & (t.provenance == PROVENANCE.index("matched"))
        np.testing.assert_allclose(again.joints[..., 3][matched], t.joints[..., 3][matched],
                                   atol=1e-4)


def _two_person_slp(path: Path) -> None:
    sk = sio.Skeleton(["nose", "tail", "racket_head"], edges=[("nose", "tail")], name="mine")
    video = sio.Video.from_filename(str(SAMPLE / "video.mp4"))
    a, b = sio.Track("player"), sio.Track("umpire")
    frames = []
    for f in range(0, 20, 2):
        pa = np.array([[10.0 + f, 20], [30, 40], [np.nan, np.nan]])
        pb = np.column_stack([np.array([[200.0, 100 + f], [210, 120], [220, 130]]),
                              [0.9, 0.8, 0.7]])
        frames.append(sio.LabeledFrame(video=video, frame_idx=f, instances=[
            sio.Instance.from_numpy(pa, skeleton=sk, track=a),
            sio.PredictedInstance.from_numpy(pb, skeleton=sk, track=b, score=0.8)]))
    sio.save_slp(sio.Labels(labeled_frames=frames, videos=[video], skeletons=[sk],
                            tracks=[a, b]), str(path), verbose=False)


def test_a_slp_of_two_instances_and_a_custom_skeleton_imports_and_exports_back(tmp_path,
                                                                               capsys):
    from kfstudio.cli import main
    from kfstudio.io.skeleton import write_skeleton
    from kfstudio.io.track import read_track

    slp = tmp_path / "two.slp"
    _two_person_slp(slp)
    sk = Skeleton(("nose", "tail", "racket_head"), ((0, 1),), (-1, 0, 0), (0, 1, 2), (),
                  (0, 1, 2))
    write_skeleton(tmp_path / "sk.json", sk)
    common = ["--video", str(SAMPLE / "video.mp4"), "--skeleton", str(tmp_path / "sk.json")]
    assert main(["import", str(slp), *common, "--out", str(tmp_path / "a.kft")]) == 0
    assert "'player' was read" in capsys.readouterr().out  # said which of the two
    t = read_track(tmp_path / "a.kft")
    assert t.joints[4, 0, 0] == pytest.approx(14.0) and t.joints[4, 2, 2] == 0
    assert main(["import", str(slp), *common, "--track-name", "umpire", "--out",
                 str(tmp_path / "b.kft")]) == 0
    u = read_track(tmp_path / "b.kft")
    assert u.joints[4, 1, 1] == pytest.approx(120.0) and u.joints[4, 2, 3] == pytest.approx(0.7)
    assert main(["import", str(slp), *common, "--track-name", "nobody", "--out",
                 str(tmp_path / "c.kft")]) == 2
    assert "no track named 'nobody'" in capsys.readouterr().err
    # reviewed in the studio's session (a correction), then exported back through sleap-io
    assert main(["export", str(tmp_path / "b.kft"), "--format", "slp", "--out",
                 str(tmp_path / "back.slp")]) == 0
    labels = sio.load_slp(str(tmp_path / "back.slp"))
    assert labels.skeletons[0].node_names == ["nose", "tail", "racket_head"]
    assert len(labels.labeled_frames) == 10


def test_a_studio_review_of_a_slp_exports_back(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.cli import main
    from kfstudio.studio.serve import start

    slp = tmp_path / "two.slp"
    _two_person_slp(slp)
    from kfstudio.io.skeleton import write_skeleton

    write_skeleton(tmp_path / "sk.json", Skeleton(("nose", "tail", "racket_head"), ((0, 1),),
                                                  (-1, 0, 0), (0, 1, 2), (), (0, 1, 2)))
    assert main(["import", str(slp), "--video", str(SAMPLE / "video.mp4"), "--skeleton",
                 str(tmp_path / "sk.json"), "--out", str(tmp_path / "a.kft")]) == 0
    server, st = start([str(SAMPLE / "video.mp4")], project=tmp_path / "p", port=0,
                       track=str(tmp_path / "a.kft"))
    try:
        st.session.edit("correct_joint", frame=4, joint=1, x=77.0, y=88.0)
        data = st.track_bytes("slp")
    finally:
        st.close()
        server.stop()
    (tmp_path / "r.slp").write_bytes(data)
    labels = sio.load_slp(str(tmp_path / "r.slp"))
    lf = next(lf for lf in labels.labeled_frames if lf.frame_idx == 4)
    np.testing.assert_allclose(lf.instances[0].numpy()[1], [77.0, 88.0])


def test_a_deeplabcut_h5_reads_like_its_csv(tmp_path):
    import pandas as pd

    from kfstudio.io.poses import write_dlc

    t = _track()
    write_dlc(tmp_path / "p.csv", t)
    frame = pd.read_csv(tmp_path / "p.csv", header=[0, 1, 2], index_col=0)
    frame.to_hdf(tmp_path / "p.h5", key="df_with_missing")
    a = read_poses(tmp_path / "p.csv")
    b = read_poses(tmp_path / "p.h5")
    assert a.names == b.names and b.source.startswith("DeepLabCut")
    np.testing.assert_allclose(a.joints, b.joints)


def test_sleap_io_errors_become_one_line_naming_the_file(tmp_path):
    bad = tmp_path / "x.slp"
    bad.write_bytes(b"not hdf5 at all")
    with pytest.raises(PosesFormatError, match=r"x\.slp: not a readable (slp|HDF5) file"):
        read_poses(bad)
    bad = tmp_path / "x.nwb"
    bad.write_bytes(b"\x89HDF\r\n")
    with pytest.raises(PosesFormatError, match=r"x\.nwb"):
        read_poses(bad)


def test_what_one_command_writes_the_other_reads(tmp_path):
    from kfstudio.io.export import export_track

    t = _track()
    export_track(t, "dlc", tmp_path / "x.dlc", 480, 360)  # a name that says nothing
    back = read_poses(tmp_path / "x.dlc", n_frames=t.n_frames)
    seen = t.joints[..., 2] > 0
    np.testing.assert_allclose(to_track(back, t.skeleton).joints[..., :2][seen],
                               t.joints[..., :2][seen], atol=0.01)


def test_a_coco_export_with_its_frames_loads_in_sleap_io_with_every_frame(tmp_path):
    from kfstudio.cli import main
    from kfstudio.io import write_video
    from kfstudio.io.track import write_track

    t = _track(n=6)
    video = tmp_path / "six.mp4"
    from kfstudio.io import open_video

    with open_video(SAMPLE / "video.mp4") as v:
        write_video(video, (v[i] for i in range(6)), v.fps, v.size)
    from dataclasses import replace

    t = replace(t, video=str(video))
    write_track(tmp_path / "t.kft", t)
    assert main(["export", str(tmp_path / "t.kft"), "--format", "coco", "--out",
                 str(tmp_path / "t.json"), "--frames", str(tmp_path / "frames")]) == 0
    labels = sio.load_coco(str(tmp_path / "t.json"), dataset_root=str(tmp_path / "frames"))
    assert sorted(lf.frame_idx for lf in labels.labeled_frames) == list(range(6))
    lf = next(lf for lf in labels.labeled_frames if lf.frame_idx == 2)
    pts = lf.instances[0].numpy()
    seen = t.joints[2, :, 2] > 0
    np.testing.assert_allclose(pts[seen], t.joints[2, seen, :2], atol=0.01)
    assert main(["export", str(tmp_path / "t.kft"), "--format", "csv", "--out",
                 str(tmp_path / "t.csv"), "--frames", str(tmp_path / "f2")]) == 2


@pytest.mark.parametrize("fmt", ["ultralytics", "analysis-h5"])
def test_files_sleap_io_writes_import(tmp_path, fmt):
    from kfstudio.io.sleap import track_to_labels

    t = _track()
    labels = track_to_labels(t)
    if fmt == "ultralytics":
        out = tmp_path / "yolo"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sio.save_ultralytics(labels, str(out), split_ratios={"train": 1.0})
        target = out
    else:
        target = tmp_path / "a.analysis.h5"
        sio.save_analysis_h5(labels, str(target))
    back = read_poses(target, "auto")
    assert back.names == t.skeleton.joints and back.n_frames >= 1
    if fmt == "analysis-h5":
        again = to_track(back, t.skeleton)
        seen = t.joints[..., 2] > 0
        np.testing.assert_allclose(again.joints[..., :2][seen], t.joints[..., :2][seen],
                                   atol=0.01)


def test_a_deeplabcut_project_folder_imports_its_labels(tmp_path):
    project = tmp_path / "golf-me-2026"
    labels = project / "labeled-data" / "clip"
    labels.mkdir(parents=True)
    (project / "config.yaml").write_text("Task: golf\nscorer: me\nbodyparts:\n- head\n"
                                         "- r_wrist\n")
    (labels / "CollectedData_me.csv").write_text(
        "scorer,,,me,me,me,me\nbodyparts,,,head,head,r_wrist,r_wrist\ncoords,,,x,y,x,y\n"
        "labeled-data,clip,img0003.png,10,20,30,40\nlabeled-data,clip,img0007.png,11,21,31,41\n")
    for target in (project, project / "config.yaml"):
        poses = read_poses(target, n_frames=10)
        assert poses.names == ("head", "r_wrist") and poses.source.startswith("DeepLabCut")
        np.testing.assert_allclose(poses.joints[7, :, :3], [[11, 21, 1], [31, 41, 1]])
        assert poses.joints[5, :, 2].sum() == 0


def test_an_hdf5_file_that_reads_forever_is_refused_in_time(monkeypatch):
    """A SLEAP file the fuzzer made (a mutated kfstudio export, kept as a fixture): HDF5
    reads one of its strings for minutes inside a call nothing can interrupt, so HDF5 files
    are read in a process of their own, with a time limit."""
    import time

    fixture = Path(__file__).parent / "fixtures" / "hdf5_string_reads_forever.slp"
    monkeypatch.setenv("KFSTUDIO_READ_SECONDS", "3")
    t = time.perf_counter()
    with pytest.raises(PosesFormatError, match="still being read after 3 s"):
        read_poses(fixture)
    assert time.perf_counter() - t < 10
