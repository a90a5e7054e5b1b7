import numpy as np
import pytest

from kfstudio.io import VideoError, open_video, write_video
from kfstudio.io.atomic import atomic_path


def test_missing_empty_and_corrupt_videos_are_named(tmp_path):
    with pytest.raises(VideoError, match="no such file"):
        open_video(tmp_path / "none.mp4")
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(VideoError, match="empty"):
        open_video(tmp_path / "empty.mp4")
    (tmp_path / "bad.mp4").write_bytes(b"\x00garbage" * 100)
    with pytest.raises(VideoError, match="corrupt"):
        open_video(tmp_path / "bad.mp4")
    with pytest.raises(VideoError, match="not a video"):
        open_video(tmp_path / "notes.txt")
    (tmp_path / "imgs").mkdir()
    with pytest.raises(VideoError, match="no images"):
        open_video(tmp_path / "imgs")


def test_image_folder_grey_and_downscale(tmp_path):
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(5):
        cv2.imwrite(str(folder / f"{i:03d}.png"), np.full((200, 400, 3), i * 40, np.uint8))
    with open_video(folder, grey=True, max_side=100) as video:
        assert len(video) == 5 and video.size == (100, 50)
        assert video[3].shape == (50, 100) and video[3][0, 0] == 120
        assert video[-1][0, 0] == 160
        with pytest.raises(IndexError, match="outside"):
            video[5]


def test_written_video_reads_back_frame_for_frame(tmp_path):
    rng = np.random.default_rng(0)
    frames = [np.full((64, 96, 3), 8 * i, np.int16) for i in range(30)]
    frames = [np.clip(f + rng.integers(0, 5, f.shape), 0, 255).astype(np.uint8) for f in frames]
    assert write_video(tmp_path / "v.mp4", frames, 29.97, (96, 64)) == 30
    with open_video(tmp_path / "v.mp4") as video:
        assert len(video) == 30 and video.fps == pytest.approx(29.97, abs=0.01)
        means = [float(video[i].mean()) for i in (29, 0, 15)]
    expected = [frames[i].mean() for i in (29, 0, 15)]
    assert means == pytest.approx(expected, abs=3)



def test_a_video_is_counted_once_and_again_when_written_anew(tmp_path, monkeypatch):
    """Counting decodes the whole video, so a process counts one file version once; the
    file written again (another length) is counted again, and every frame still reads."""
    from kfstudio.io import video as video_module

    counted = []
    decode = video_module.VideoReader._decode_count
    monkeypatch.setattr(video_module.VideoReader, "_decode_count",
                        lambda self: counted.append(self.path) or decode(self))
    path = tmp_path / "v.mp4"
    write_video(path, [np.full((48, 64, 3), 10 + 4 * i, np.uint8) for i in range(20)],
                25.0, (64, 48))
    for _ in range(3):
        with open_video(path) as video:
            assert len(video) == 20 and float(video[0].mean()) == pytest.approx(10, abs=3)
            assert float(video[19].mean()) == pytest.approx(86, abs=3)
    assert len(counted) == 1
    write_video(path, [np.full((48, 64, 3), 200, np.uint8)] * 7, 25.0, (64, 48))
    with open_video(path) as video:
        assert len(video) == 7 and float(video[6].mean()) == pytest.approx(200, abs=3)
    assert len(counted) == 2

@pytest.mark.parametrize("costs", [(None, None), (1.0, 1e-6), (1e-6, 1.0)],
                         ids=["unmeasured", "always-seek", "always-forward"])
def test_random_access_gives_the_frame_asked_for_seeking_or_decoding_forward(tmp_path, costs):
    """A read reaches its frame by a seek or by decoding forward, whichever the measured
    costs say is cheaper (forced each way here): the frame is the same either way."""
    frames = [np.full((48, 64, 3), 10 + 2 * i, np.uint8) for i in range(120)]
    write_video(tmp_path / "v.mp4", frames, 25.0, (64, 48))
    with open_video(tmp_path / "v.mp4", cache=1) as video:
        in_order = [video[i].copy() for i in range(len(video))]  # decoded once, forwards
    means = [float(f.mean()) for f in in_order]
    assert np.all(np.diff(means) > 0.5)  # every frame told apart from its neighbours
    with open_video(tmp_path / "v.mp4", cache=1) as video:
        for i in [0, 1, 5, 40, 39, 119, 3, 60, 61, 62, 100, 20, 21, 110]:
            video._grab_s, video._seek_s = costs
            assert np.array_equal(video[i], in_order[i]), i


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    target = tmp_path / "x.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash")
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


@pytest.mark.shared_data
def test_weizmann_and_pose2sim_readers(shared_data):
    from kfstudio.io.shared import (
        pose2sim_video,
        read_pose2sim_keypoints,
        read_weizmann_masks,
        weizmann_frames_dir,
    )

    masks = read_weizmann_masks("eli_jack")
    assert masks.shape == (51, 144, 180) and masks.dtype == bool
    with open_video(weizmann_frames_dir("eli_jack")) as video:
        assert len(video) == 51 and video.size == (180, 144)
    with open_video(pose2sim_video(1), max_side=480) as video:
        assert len(video) == 100 and video.fps == pytest.approx(60, abs=0.5)
        size = video.size
    truth = read_pose2sim_keypoints(1, 60.0, size, scale=size[1] / 1920)
    assert truth.n_frames == 100 and truth.source["kind"] == "estimator"
    seen = truth.joints[:, :, 2] > 0
    assert seen.mean() > 0.8
    xy = truth.joints[seen][:, :2]
    assert (xy[:, 0] >= 0).all() and (xy[:, 0] < size[0]).all() and (xy[:, 1] < size[1]).all()


@pytest.mark.parametrize("doc, message", [
    ({"format": "x", "format_version": 1}, None),
    ([], '"format" must be "x"'),
    ({"format": "y", "format_version": 1}, '"format" must be "x"'),
    ({"format": "x"}, "must be an integer, got None"),
    ({"format": "x", "format_version": "1"}, "must be an integer"),
    ({"format": "x", "format_version": True}, "must be an integer"),
    ({"format": "x", "format_version": 3}, "made by a newer kfstudio"),
])
def test_every_format_checks_its_header_alike(doc, message):
    from kfstudio.io.header import check_header

    if message is None:
        assert check_header(doc, "x", 2, "f.json", ValueError) == 1
    else:
        with pytest.raises(ValueError, match=f"^f.json: .*{message}"):
            check_header(doc, "x", 2, "f.json", ValueError)


def test_cached_correspondences_round_trip_exactly_and_damage_is_a_miss(tmp_path):
    from kfstudio.io.cache import ResultCache, pack_pairs, unpack_pairs

    rng = np.random.default_rng(0)
    pairs = [None, (np.arange(5), rng.integers(-300, 300, (5, 2)).astype(np.float64)),
             (np.zeros(0, np.int64), np.zeros((0, 2))), (np.array([7, 2]), np.array([[0.5, 1e-9],
                                                                                     [3.0, -2.0]]))]
    packed = pack_pairs(pairs)
    assert packed["pair_disp"].dtype == np.float64  # 1e-9 is not a float32: kept exact
    assert pack_pairs(pairs[:3])["pair_disp"].dtype == np.float32  # whole pixels: lossless
    back = unpack_pairs(packed["pair_counts"], packed["pair_keys"], packed["pair_disp"])
    assert back[0] is None
    for a, b in zip(pairs[1:], back[1:], strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    assert unpack_pairs(packed["pair_counts"], packed["pair_keys"][:-1],
                        packed["pair_disp"][:-1]) is None
    cache = ResultCache(tmp_path, __file__)
    n = len(pairs)
    args = (np.zeros(n), np.ones(n), np.zeros((n, 14, 4)), "jkey", np.zeros((n, 2), np.int64),
            np.zeros((n, 4)), None, pairs)
    cache.save_keyframe("k", *args)
    hit = cache.load_keyframe("k", n)
    assert hit[3] == "jkey" and hit[6] is None and len(hit[7]) == n
    assert cache.load_keyframe("k", n + 1) is None  # another video length: a miss
    (cache.dir / "kf-k.npz").write_bytes(b"PK\x03\x04 damaged")
    assert cache.load_keyframe("k", n) is None


def test_the_subject_is_followed_past_a_bystander_and_a_split_detection():
    from kfstudio.io.shared import follow_person

    rng = np.random.default_rng(3)
    base = rng.uniform(0, 100, (25, 2))

    def person(shift, conf, joints=slice(None)):
        k = np.zeros((25, 3))
        k[:, :2] = base + shift
        k[joints, 2] = conf
        return k

    bystander = person((900.0, 0.0), 0.5)
    frames = [
        [person((0.0, 0.0), 0.7), bystander],
        [bystander, person((3.0, 1.0), 0.4)],                       # bystander more confident
        [],                                                         # nobody detected
        [person((6.0, 2.0), 0.6, slice(0, 12)), bystander,          # the subject split in two
         person((6.0, 2.0), 0.6, slice(12, 25))],
    ]
    out = follow_person(frames)
    assert out[2] is None
    np.testing.assert_array_equal(out[0], frames[0][0])
    np.testing.assert_array_equal(out[1], frames[1][1])
    assert (out[3][:, 2] == 0.6).all()  # every joint from one of the subject's halves
    np.testing.assert_allclose(out[3][:, :2], base + (6.0, 2.0))
    # choosing by confidence alone would have taken the bystander in frame 1
    assert max(frames[1], key=lambda p: p[:, 2].mean()) is bystander


def test_a_cut_short_mp4_is_one_line_without_ffmpegs_own(tmp_path):
    """FFmpeg's "moov atom not found" (printed by C code inside OpenCV) no longer comes
    before kfstudio's line."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    sample = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
    cut = tmp_path / "cut.mp4"
    cut.write_bytes((sample / "video.mp4").read_bytes()[2000:5000])
    env = {k: v for k, v in os.environ.items() if k != "OPENCV_FFMPEG_LOGLEVEL"}
    run = subprocess.run([sys.executable, "-c", "import sys; from kfstudio.cli import main; "
                          "sys.exit(main(sys.argv[1:]))", "track", str(cut), "--library",
                          str(sample / "library.kfl"), "--out", str(tmp_path / "t.kft")],
                         capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"kfstudio track: error: {cut}: OpenCV cannot open it (corrupt or unknown format)"]


def test_mediapipe_landmarks_read_as_the_person_skeleton(tmp_path):
    import csv

    from kfstudio.io.shared import read_mediapipe_csv

    frames = [np.zeros((64, 32, 3), np.uint8)] * 3
    write_video(tmp_path / "v.mp4", frames, 30.0, (32, 64))
    rows = []
    for t in range(3):
        row = {"frame": t}
        for i in range(33):
            row.update({f"x_{i}": 0.5, f"y_{i}": 0.5, f"z_{i}": 0.0, f"v_{i}": 0.9})
        row.update({"x_11": 0.25, "y_11": 0.25, "x_12": 0.75, "y_12": 0.5})  # the shoulders
        row["v_15"] = 0.2  # the left wrist barely seen
        row["phase"] = "Setup" if t < 2 else "Downswing"
        rows.append(row)
    with open(tmp_path / "v.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    truth, starts = read_mediapipe_csv(tmp_path / "v.mp4", tmp_path / "v.csv")
    names = list(truth.joint_names)
    assert truth.joints.shape == (3, 14, 3) and (truth.width, truth.height) == (32, 64)
    assert truth.joints[0, names.index("l_shoulder"), :2] == pytest.approx((8, 16))
    assert truth.joints[0, names.index("neck"), :2] == pytest.approx((16, 24))  # between them
    assert truth.joints[0, names.index("l_wrist"), 2] == 0  # under the visibility threshold
    assert truth.joints[0, names.index("r_wrist"), 2] == 2
    assert starts["Downswing"] == 2 and starts["Takeaway"] == -1
    assert truth.events == ((2, "Downswing"),)
    with open(tmp_path / "bad.csv", "w") as f:
        f.write("frame,x_0,y_0\n0,0.5,0.5\n")
    with pytest.raises(ValueError, match="not MediaPipe landmarks"):
        read_mediapipe_csv(tmp_path / "v.mp4", tmp_path / "bad.csv")
