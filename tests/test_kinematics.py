"""A stroke read off the tracked joints' motion (track.kinematics, detection.detect_by_motion)."""

import itertools

import numpy as np
import pytest

from kfstudio.model import EdgeSet, Keyframe, Skeleton
from kfstudio.track.kinematics import motion_events, movements, progress

SK = Skeleton.person()


def _keyframe(name: str, joints: np.ndarray, height: float = 100.0) -> Keyframe:
    j = np.zeros((len(SK.joints), 3))
    j[:, :2], j[:, 2] = joints, 2
    edges = EdgeSet(np.zeros((0, 2)), np.zeros(0))
    return Keyframe(name=name, half="upper", source="test", frame=0,
                    box=(0.0, 0.0, height, height), edges=edges, joints=j,
                    support=tuple(np.zeros(0, np.int64) for _ in SK.joints))


def _poses(rng):
    a = rng.uniform(0, 100, (len(SK.joints), 2))
    b = a.copy()
    b[SK.index("r_wrist")] += (40, 60)  # the arm swings; the rest barely moves
    b[SK.index("r_elbow")] += (20, 30)
    return a, b


def _swing(a, b, n, start, length):
    """(n, J, 2): pose a, from ``start`` a cosine ramp of ``length`` frames to b, then b (a
    still top, then a fast downswing, as in golf)."""
    out = np.repeat(a[None], n, axis=0)
    u = 0.5 - 0.5 * np.cos(np.pi * np.arange(length + 1) / length)
    out[start:start + length + 1] = a + u[:, None, None] * (b - a)
    out[start + length + 1:] = b
    return out


def test_the_onset_peak_and_end_of_a_movement_from_rest():
    rng = np.random.default_rng(0)
    a, b = _poses(rng)
    joints = _swing(a, b, 120, 50, 12)
    ka, kb = _keyframe("top", a), _keyframe("follow", b)
    ids = list(SK.upper)
    s = progress(joints, np.full(120, 100.0), ka, kb, ids)
    assert s[:50] == pytest.approx(0.0, abs=1e-9) and s[62] == pytest.approx(1.0)
    kept, _ = motion_events(s, "onset")
    assert [e["frame"] for e in kept] == [e["onset"] for e in kept]
    assert len(kept) == 1 and abs(kept[0]["frame"] - 50) <= 2
    assert kept[0]["progress"] == pytest.approx(1.0, abs=0.05)
    peak, _ = motion_events(s, "peak")
    assert abs(peak[0]["frame"] - 56) <= 1  # the cosine ramp is fastest half way
    end, _ = motion_events(s, "end")
    # the pose reaches b at 62; the 3-frame mean step stays > 0 one frame past it
    assert abs(end[0]["frame"] - 62) <= 1 and end[0]["end"] == end[0]["frame"]
    with pytest.raises(ValueError, match="at must be"):
        motion_events(s, "middle")


def test_people_of_another_size_and_place_move_the_same_way():
    """The video's joints over its region height, the key frames' over theirs: a person
    twice the size, elsewhere in the image, gives the same progress."""
    rng = np.random.default_rng(1)
    a, b = _poses(rng)
    joints = _swing(a, b, 90, 30, 8)
    ka, kb = _keyframe("top", a), _keyframe("follow", b)
    ids = list(SK.upper)
    s = progress(joints, np.full(90, 100.0), ka, kb, ids)
    big = progress(2 * joints + (300, 50), np.full(90, 200.0), ka, kb, ids)
    assert np.allclose(np.diff(big), np.diff(s))
    assert motion_events(big)[0] == motion_events(s)[0]


def test_several_strokes_are_found_and_small_movements_left_out():
    rng = np.random.default_rng(2)
    a, b = _poses(rng)
    joints = _swing(a, b, 200, 30, 10)
    # back to pose a between the strokes, slowly (progress falls: not a movement)
    joints[60:110] = b + np.linspace(0, 1, 50)[:, None, None] * (a - b)
    joints[110:] = _swing(a, b, 90, 10, 10)
    joints[111:117] += np.sin(np.linspace(0, np.pi, 6))[:, None, None] * 0.05 * (b - a)
    ka, kb = _keyframe("top", a), _keyframe("follow", b)
    s = progress(joints, np.full(200, 100.0), ka, kb, list(SK.upper))
    kept, left = motion_events(s)
    assert [abs(e["frame"] - f) <= 2 for e, f in zip(kept, (30, 120), strict=True)] == [True] * 2
    assert left and all(e["progress"] < 0.1 for e in left)
    # every rising run is one movement: the runs do not overlap and cover the rises
    runs = movements(s)
    assert all(r["first"] <= r["onset"] <= r["peak"] <= r["last"] for r in runs)
    assert all(p["last"] < q["first"] for p, q in itertools.pairwise(runs))


def test_nothing_moving_is_no_stroke():
    rng = np.random.default_rng(3)
    a, b = _poses(rng)
    # a tracker's jitter: no movement covers a tenth of the way
    still = np.repeat(a[None], 50, axis=0) + rng.normal(0, 1e-3, (50, len(SK.joints), 2))
    s = progress(still, np.full(50, 100.0), _keyframe("top", a), _keyframe("f", b),
                 list(SK.upper))
    assert motion_events(s)[0] == []


def test_a_frame_without_joints_is_no_movement():
    """A track's frame with no estimate (its joints at 0) would read as a jump: its
    progress is interpolated from the frames around it."""
    rng = np.random.default_rng(5)
    a, b = _poses(rng)
    joints = _swing(a, b, 80, 40, 10)
    holes = joints.copy()
    holes[[15, 16, 60]] = 0.0
    seen = np.ones(80, bool)
    seen[[15, 16, 60]] = False
    ka, kb = _keyframe("top", a), _keyframe("follow", b)
    ids = list(SK.upper)
    s = progress(joints, np.full(80, 100.0), ka, kb, ids)
    filled = progress(holes, np.full(80, 100.0), ka, kb, ids, seen)
    assert np.allclose(filled, s)
    assert motion_events(filled) == motion_events(s)
    assert len(motion_events(progress(holes, np.full(80, 100.0), ka, kb, ids))[0]) > 1
    with pytest.raises(ValueError, match="no frame of the track"):
        progress(joints, np.full(80, 100.0), ka, kb, ids, np.zeros(80, bool))


def test_bad_input_is_named():
    rng = np.random.default_rng(4)
    a, b = _poses(rng)
    ka = _keyframe("top", a)
    with pytest.raises(ValueError, match="same pose"):
        progress(np.zeros((5, len(SK.joints), 2)), np.ones(5), ka, _keyframe("top2", a),
                 list(SK.upper))
    with pytest.raises(ValueError, match="no joint in common"):
        progress(np.zeros((5, len(SK.joints), 2)), np.ones(5), ka, _keyframe("f", b), [])
    with pytest.raises(ValueError, match="no region"):
        progress(np.zeros((5, len(SK.joints), 2)), np.zeros(5), ka, _keyframe("f", b),
                 list(SK.upper))
    with pytest.raises(ValueError, match="at must be"):
        motion_events(np.zeros(5), "middle")
