import json

import numpy as np
import pytest

from kfstudio.cli import main
from kfstudio.io import open_video, read_masks, read_truth
from kfstudio.io.truth import TruthFormatError, truth_to_dict, write_truth
from kfstudio.synth.motion import SKELETON, Motion, join_motions, procedural_tennis, retarget_penn
from kfstudio.synth.render import RenderOptions, render_sequence


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    out = tmp_path_factory.mktemp("clip")
    assert main(["synth", "--out", str(out), "--seconds", "6", "--seed", "3",
                 "--strokes", "F,B", "--size", "320x240"]) == 0
    return out


def test_video_has_exactly_n_frames_and_truth_round_trips(clip, tmp_path):
    truth = read_truth(clip / "truth.json")
    assert truth.n_frames == 150 and truth.fps == 25.0
    with open_video(clip / "video.mp4") as video:
        assert len(video) == truth.n_frames
        assert video.size == (320, 240)
        frames = list(video)
    assert len(frames) == truth.n_frames
    assert [lab for _, lab in truth.events] == ["forehand_start", "backhand_start"]
    write_truth(tmp_path / "t.json", truth)
    again = read_truth(tmp_path / "t.json")
    np.testing.assert_allclose(again.joints, truth.joints)
    assert truth_to_dict(again) == truth_to_dict(truth)


def test_random_access_equals_sequential_decoding(clip):
    with open_video(clip / "video.mp4", cache=2) as video:
        frames = [f.copy() for f in video]
        rng = np.random.default_rng(0)
        for i in rng.integers(0, len(frames), 25):
            np.testing.assert_array_equal(video[int(i)], frames[int(i)])


def test_visible_joints_lie_on_the_rendered_person(clip):
    truth = read_truth(clip / "truth.json")
    masks = read_masks(clip / "masks.npz")
    assert masks.shape == (150, 240, 320)
    n_visible = 0
    for f in range(truth.n_frames):
        for x, y, v in truth.joints[f]:
            if v == 2:
                assert masks[f, int(round(y)), int(round(x))]
                n_visible += 1
        x0, y0, x1, y1 = truth.boxes[f]
        ys, xs = np.nonzero(masks[f])
        assert (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) == (x0, y0, x1, y1)
    assert n_visible > 0.8 * truth.n_frames * len(SKELETON.joints)


def test_same_seed_same_output(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert main(["synth", "--out", str(out), "--seconds", "1", "--seed", "9",
                     "--size", "160x120"]) == 0
    assert (a / "truth.json").read_bytes() == (b / "truth.json").read_bytes()
    with open_video(a / "video.mp4") as va, open_video(b / "video.mp4") as vb:
        for fa, fb in zip(va, vb, strict=True):
            np.testing.assert_array_equal(fa, fb)


def test_nan_joints_are_marked_absent_and_wrong_shapes_are_refused():
    motion = procedural_tennis(0.4, np.random.default_rng(0), height=100, centre=(80, 60))
    joints = motion.joints.copy()
    joints[:, SKELETON.index("l_wrist")] = np.nan
    from dataclasses import replace

    frames = list(render_sequence(replace(motion, joints=joints),
                                  RenderOptions(160, 120, person_height=100), 0))
    assert all(fr.joints[SKELETON.index("l_wrist"), 2] == 0 for fr in frames)
    with pytest.raises(ValueError, match="shape"):
        list(render_sequence(replace(motion, joints=joints[:, :10]), RenderOptions(), 0))
    with pytest.raises(ValueError, match=r"\(T, 13, 2\)"):
        retarget_penn(np.zeros((10, 12, 2)))


def test_strokes_follow_the_requested_order_and_timing():
    rng = np.random.default_rng(1)
    m = procedural_tennis(20, rng, strokes=["forehand"] * 4 + ["backhand"])
    labels = [lab for _, lab in m.events]
    assert labels == ["forehand_start"] * 4 + ["backhand_start"]
    starts = np.array([f for f, _ in m.events])
    assert np.all(np.diff(starts) >= 25 * 1.2)  # a stroke lasts about 1.5 s at 25 fps


def test_slow_motion_stretches_the_motion_and_its_events():
    from kfstudio.synth.sequence import slowed

    rng = np.random.default_rng(1)
    m = procedural_tennis(6, rng, strokes=["forehand"])
    s = slowed(m, 0.25)
    assert len(s.joints) == 4 * (len(m.joints) - 1) + 1
    np.testing.assert_allclose(s.joints[::4], m.joints)  # the original frames are kept
    np.testing.assert_allclose(s.joints[2], (m.joints[0] + m.joints[1]) / 2)
    assert [f for f, _ in s.events] == [4 * f for f, _ in m.events]


def test_truth_errors_name_the_problem(tmp_path):
    p = tmp_path / "t.json"
    p.write_text("{nope")
    with pytest.raises(TruthFormatError, match="not valid JSON"):
        read_truth(p)
    p.write_text(json.dumps({"format": "kfstudio-truth", "format_version": 9}))
    with pytest.raises(TruthFormatError, match="newer kfstudio"):
        read_truth(p)


def test_bad_cli_arguments_exit_with_a_message(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path), "--size", "big"]) == 2
    assert "--size" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path), "--motion", "mocap"]) == 2


@pytest.mark.shared_data
def test_penn_strokes_render(shared_data, tmp_path):
    from kfstudio.io.shared import penn_ids, read_penn

    ids = penn_ids("tennis_forehand")
    assert len(ids) == 157 and len(penn_ids("tennis_serve")) == 186
    penn = read_penn(ids[0])
    assert penn.joints.shape[1:] == (13, 2) and penn.action == "tennis_forehand"
    motion = retarget_penn(penn.joints, height=120, centre=(120, 90))
    assert np.isfinite(motion.joints).all()
    # retargeted bones have the renderer's lengths (up to foreshortening, never longer)
    upper = np.linalg.norm(motion.joints[:, SKELETON.index("r_elbow")]
                           - motion.joints[:, SKELETON.index("r_shoulder")], axis=1)
    assert upper.max() <= 0.16 * 120 + 1e-6
    assert main(["synth", "--out", str(tmp_path), "--motion", f"penn:{ids[1]}",
                 "--size", "240x180"]) == 0
    assert read_truth(tmp_path / "truth.json").events[0][1] == "forehand_start"
    serve = penn_ids("tennis_serve")[0]
    assert main(["synth", "--out", str(tmp_path / "two"), "--motion",
                 f"penn:{ids[1]}+{serve}", "--size", "240x180"]) == 0
    truth = read_truth(tmp_path / "two" / "truth.json")
    assert [lab for _, lab in truth.events] == ["forehand_start", "forehand_contact",
                                                "serve_start", "serve_contact"]
    assert truth.events[0][0] < truth.events[1][0] < truth.events[2][0] < truth.events[3][0]
    assert truth.source["motion"] == f"penn:{ids[1]}+{serve}"
    assert main(["synth", "--out", str(tmp_path / "bad"), "--motion", "penn:1+x"]) == 2
    golf = penn_ids("golf_swing")
    assert len(golf) == 166 and golf[0] == 789 and read_penn(golf[0]).action == "golf_swing"
    assert set(penn_ids()) == set(ids) | set(penn_ids("tennis_serve")) | set(golf)
    assert main(["synth", "--out", str(tmp_path / "golf"), "--motion", f"penn:{golf[0]}",
                 "--size", "240x180"]) == 0
    truth = read_truth(tmp_path / "golf" / "truth.json")
    assert [lab for _, lab in truth.events] == ["swing_start", "swing_top", "swing_impact"]
    assert truth.events[0][0] < truth.events[1][0] < truth.events[2][0]
    with pytest.raises(ValueError, match="golf_swing"):
        penn_ids("golf")


def test_contact_is_the_striking_wrists_speed_peak():
    from kfstudio.io.shared import PENN_JOINTS
    from kfstudio.synth.motion import contact_frame, retarget_penn

    rng = np.random.default_rng(3)
    xy = 200 + rng.normal(0, 0.05, (40, 13, 2))  # a still player with a little jitter
    right, left = PENN_JOINTS.index("r_wrist"), PENN_JOINTS.index("l_wrist")
    t = np.arange(40)
    # the right wrist's swing is fastest on the step that ends at frame 22, the left
    # wrist's (slower) at frame 10
    xy[:, right, 0] += 60.0 / (1 + np.exp(-(t - 21.5) / 1.5))
    xy[:, left, 1] += 25.0 / (1 + np.exp(-(t - 9.5) / 1.5))
    assert contact_frame(xy) == 22
    xy[5:8, right] = 0.0  # a missing label is interpolated, not read as a jump to (0, 0)
    assert contact_frame(xy) == 22
    m = retarget_penn(xy, label="forehand_start")
    (start, a), (contact, b) = m.events
    assert (a, b) == ("forehand_start", "forehand_contact")
    assert contact == start + round(22 / 30 * 25)  # Penn's 30 fps resampled to 25
    with pytest.raises(ValueError, match="shape"):
        contact_frame(np.zeros((1, 13, 2)))


def test_golf_top_is_the_downswings_start_and_impact_the_hands_lowest():
    from kfstudio.io.shared import PENN_JOINTS
    from kfstudio.synth.motion import golf_frames, retarget_penn

    rng = np.random.default_rng(5)
    n = 50
    xy = np.zeros((n, 13, 2))
    xy[:, :, 0] = 200 + rng.normal(0, 0.05, (n, 13))
    xy[:, :, 1] = np.linspace(50, 250, 13)[None] + rng.normal(0, 0.05, (n, 13))  # 200 px tall
    right, left = PENN_JOINTS.index("r_wrist"), PENN_JOINTS.index("l_wrist")
    # the hands (y down): at address 180, up to 60 at frame 20, resting there to frame 27
    # (within 5 % of the height: 2 px higher at 24), down to 190 at 32, then up to 70
    hands = np.interp(np.arange(n), [0, 5, 20, 24, 27, 32, 40, 49],
                      [180, 180, 62, 60, 64, 190, 70, 70])
    for j in (right, left):
        xy[:, j, 1] = hands + rng.normal(0, 0.05, n)
    top, impact = golf_frames(xy)
    assert top == 27 and impact == 32
    xy[10:12, right] = 0.0  # a missing label is interpolated, not read as the hands at y 0
    assert golf_frames(xy) == (27, 32)
    m = retarget_penn(xy, label="swing_start")
    assert [lab for _, lab in m.events] == ["swing_start", "swing_top", "swing_impact"]
    assert m.implement == "club"
    assert m.events[1][0] == m.events[0][0] + round(27 / 30 * 25)
    assert retarget_penn(xy, label="forehand_start").implement == "racket"
    with pytest.raises(ValueError, match="implement"):
        Motion(np.zeros((2, 14, 2)), (), "bat")
    with pytest.raises(ValueError, match="different implements"):
        join_motions([m, retarget_penn(xy, label="forehand_start")])


def test_a_golfer_holds_a_club_on_a_course():
    from kfstudio.synth.render import PART_ID

    rng = np.random.default_rng(0)
    pose = procedural_tennis(0.2, rng, height=150, centre=(160, 130)).joints
    frames = {}
    for implement in ("racket", "club", "none"):
        m = Motion(pose, (), implement)
        frames[implement] = next(render_sequence(m, RenderOptions(width=320, height=240,
                                                                  person_height=150), 4))
    # the same seed, person and pose: only what the hands hold and the scene differ
    assert frames["club"].mask.sum() > frames["none"].mask.sum()
    assert frames["racket"].mask.sum() > frames["none"].mask.sum()
    grass = frames["club"].image[-5:].reshape(-1, 3).mean(axis=0)
    assert grass[1] > grass[0] + 40 and grass[1] > grass[2] + 40  # green (BGR), not court
    assert "club" in PART_ID


def test_joined_motions_blend_from_one_to_the_next_and_keep_their_events():
    a = Motion(np.zeros((5, 14, 2)), ((1, "forehand_start"),))
    b = Motion(np.full((4, 14, 2), 11.0), ((0, "serve_start"), (2, "forehand_start")))
    b.joints[:, 3] = np.nan  # absent in the second motion: absent in the blend too
    joined = join_motions([a, b], blend=10)
    assert joined.joints.shape == (5 + 10 + 4, 14, 2)
    assert joined.events == ((1, "forehand_start"), (15, "serve_start"),
                             (17, "forehand_start"))
    bridge = joined.joints[5:15, 0, 0]
    assert np.allclose(bridge, np.arange(1, 11))  # 0 -> 11 in steps of 1
    assert np.isnan(joined.joints[5:, 3]).all() and np.isfinite(joined.joints[:5, 3]).all()
    assert np.array_equal(join_motions([a]).joints, a.joints)
    with pytest.raises(ValueError, match="at least one"):
        join_motions([])


def test_a_serve_goes_overhead_and_back_without_rewinding():
    rng = np.random.default_rng(4)
    moves = procedural_tennis(12.0, rng, strokes=["serve", "forehand", "serve"])
    assert [lab for _, lab in moves.events] == ["serve_start", "forehand_start", "serve_start"]
    j = {name: i for i, name in enumerate(SKELETON.joints)}
    start, nxt = moves.events[0][0], moves.events[1][0]
    serve = moves.joints[start:nxt]
    # at contact the racket hand is above the head; afterwards it ends on the player's left
    # (the image's right) before standby
    assert (serve[:, j["r_wrist"], 1] < serve[:, j["head"], 1] - 20).any()
    assert (serve[:, j["r_wrist"], 0] > serve[:, j["neck"], 0] + 10).any()
    # no jumps (a fast serve moves the wrist about 40 px per frame at its fastest)
    step = np.linalg.norm(np.diff(moves.joints, axis=0), axis=2)
    assert np.nanmax(step) < 60
    # after the follow-through (at most 1.25 s / 0.85 into the serve) the arm comes down
    # to standby; without the whole-turn offset it would wind back over the head
    after = moves.joints[start + int(np.ceil(1.25 / 0.85 * 25)) : nxt]
    assert len(after) > 5
    assert (after[:, j["r_wrist"], 1] > after[:, j["neck"], 1] + 20).all()
    # and stands still before the next stroke, in the same standby pose as before the serve
    assert np.linalg.norm(moves.joints[nxt - 1] - moves.joints[start - 1], axis=1).max() < 15


def test_strokes_letters_include_the_serve(tmp_path):
    assert main(["synth", "--out", str(tmp_path / "s"), "--seconds", "4", "--strokes", "S",
                 "--size", "160x120"]) == 0
    assert [lab for _, lab in read_truth(tmp_path / "s" / "truth.json").events] == [
        "serve_start"]
