"""A correction fuses only the frames near it again (track.corrections), and agrees with
fusing the whole video again with it among the anchors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kfstudio.model import PROVENANCE, Library, Skeleton, Track
from kfstudio.track import corrections as corr
from kfstudio.track.corrections import (
    REACH,
    SEAM_TOL,
    FusionInput,
    corrected_reference,
    corrected_track,
    correction_windows,
)
from kfstudio.track.temporal import FusionConfig, fuse_joints
from tests.test_fusion_spread import _ranged  # frame_range over a list of frames

N, STEP = 400, (0.5, 0.25)
CONFIG = FusionConfig(track_frames=20)  # windows of 60 frames either side


def _video():
    """A texture sliding by STEP px a frame and two points on it (their truth per frame)."""
    rng = np.random.default_rng(7)
    big = cv2.GaussianBlur(rng.integers(0, 255, (800, 1100)).astype(np.uint8), (5, 5), 1.5)
    frames = []
    for t in range(N):
        m = np.float32([[1, 0, -STEP[0] * t], [0, 1, -STEP[1] * t]])
        frames.append(cv2.warpAffine(big, m, (640, 480), borderMode=cv2.BORDER_REFLECT))
    start = np.array([[300.0, 200.0], [340.0, 260.0]])
    truth = start[None] - np.arange(N)[:, None, None] * np.array(STEP)  # the texture moves
    return frames, truth


def _run(frames, truth, biased: tuple[int, int], noise: float):
    """A fused run: key frames at both ends, the matcher 25 px off on the ``biased`` frames
    and ``noise`` px off everywhere."""
    rng = np.random.default_rng(3)
    joints = np.zeros((N, 2, 4))
    joints[:, :, :2] = truth + rng.normal(0, noise, (N, 2, 2))
    joints[:, :, 2] = joints[:, :, 3] = 1.0
    joints[biased[0]:biased[1], :, 0] += 25.0
    prov = np.full((N, 2), PROVENANCE.index("matched"), np.uint8)
    prov[[0, -1]] = PROVENANCE.index("keyframe")
    joints[[0, -1], :, :2] = truth[[0, -1]]
    boxes = np.tile([200.0, 100.0, 440.0, 380.0], (N, 1))
    fused, _ = fuse_joints(lambda: iter(frames), joints, prov, boxes, CONFIG,
                           frame_range=_ranged(frames))
    sk = Skeleton(("a", "b"), ((0, 1),), (-1, 0), (0, 1), (), (0, 1))
    given = FusionInput(joints, prov, boxes, CONFIG, None, Library(sk, ()), (640, 480))
    return Track(sk, 25.0, "v.mp4", (), (), np.zeros((N, 0), np.int32),
                 np.zeros((N, 0), np.float32), fused.astype(np.float32), prov,
                 fusion_input=given)


@pytest.fixture(scope="module")
def video():
    return _video()


@pytest.fixture(scope="module")
def run(video):
    """The matcher near the truth everywhere: a correction's pull stays near it."""
    return (*video, _run(*video, (0, 0), 3.0))


@pytest.fixture(scope="module")
def biased(video):
    """The matcher 25 px off on frames 60-140: a correction's pull carries along them."""
    return (*video, _run(*video, (60, 140), 1.0))


def _full(frames, track, fix):
    """The reference: the whole video fused again with the corrections among the anchors."""
    return corrected_reference(track, fix, _ranged(frames)).joints


def test_windows_reach_either_side_and_merge():
    reach = REACH * CONFIG.track_frames
    assert correction_windows([100], N, CONFIG) == [(100 - reach, 100 + reach + 1)]
    assert correction_windows([5, N - 5], N, CONFIG) == [(0, 5 + reach + 1), (N - 5 - reach, N)]
    assert correction_windows([100, 80, 90], N, CONFIG) == [(80 - reach, 100 + reach + 1)]
    assert len(correction_windows([10, 10 + 2 * reach + 1], N, CONFIG)) == 1  # they touch
    with pytest.raises(ValueError, match="frame 400"):
        correction_windows([N], N, CONFIG)


def test_a_correction_fuses_its_window_again_as_a_full_fusion_would(run):
    frames, truth, track = run
    fix = {100: {0: [*truth[100, 0], 1.0], 1: [*truth[100, 1], 1.0]}}
    log, kept = [], {}
    out = corrected_track(track, fix, _ranged(frames, log), kept)
    a, b = correction_windows(fix, N, CONFIG)[0]
    assert [k[:2] for k in kept] == [(a, b)]  # it held: not grown
    margin = CONFIG.track_frames  # only the window's frames and its margins were read
    assert all(a - margin <= s and e <= b + margin for s, e in log)
    full = _full(frames, track, fix)
    height = track.fusion_input.boxes[0, 3] - track.fusion_input.boxes[0, 1]
    inside = np.abs(out.joints[a:b, :, :2] - full[a:b, :, :2]).max()
    assert inside < SEAM_TOL * height, inside
    np.testing.assert_array_equal(out.joints[:a], track.joints[:a])  # outside: the run's
    np.testing.assert_array_equal(out.joints[b:], track.joints[b:])
    assert (out.provenance[100] == PROVENANCE.index("user")).all()
    np.testing.assert_allclose(out.joints[100, :, :2], truth[100], atol=1e-4)
    assert (out.joints[100, :, 3] == 1).all()


def test_a_correction_whose_pull_carries_far_is_fused_as_far(biased):
    frames, truth, track = biased
    fix = {100: {0: [*truth[100, 0], 1.0], 1: [*truth[100, 1], 1.0]}}
    kept = {}
    out = corrected_track(track, fix, _ranged(frames), kept)
    assert [v[1] for v in kept.values()][-1] == (0, N)  # grown to the whole video
    np.testing.assert_allclose(out.joints[:, :, :2], _full(frames, track, fix)[:, :, :2],
                               atol=1e-3)
    err = lambda j: np.hypot(*(j[60:140, :, :2] - truth[60:140]).reshape(-1, 2).T).mean()  # noqa: E731
    assert err(out.joints) < 0.3 * err(track.joints)  # it pulled the whole biased stretch


def test_the_seams_are_continuous_and_no_correction_gives_the_run_back(run):
    frames, truth, track = run
    fix = {100: {0: [*truth[100, 0], 1.0]}}
    out = corrected_track(track, fix, _ranged(frames))
    a, b = correction_windows(fix, N, CONFIG)[0]
    height = track.fusion_input.boxes[0, 3] - track.fusion_input.boxes[0, 1]
    seam = np.abs(out.joints[[a, b - 1], :, :2] - track.joints[[a, b - 1], :, :2]).max()
    assert seam < 0.1 * SEAM_TOL * height, seam  # the window's ends meet the run's frames
    same = corrected_track(track, {}, _ranged(frames))
    np.testing.assert_array_equal(same.joints, track.joints)


def test_windows_kept_are_not_fused_again(run, monkeypatch):
    frames, truth, track = run
    calls = []
    real = corr.fuse_window
    monkeypatch.setattr(corr, "fuse_window", lambda *a: calls.append(a[-1]) or real(*a))
    kept: dict = {}
    one = {30: {0: [*truth[30, 0], 1.0]}}
    two = {**one, 170: {1: [*truth[170, 1], 1.0]}}
    first = corrected_track(track, one, _ranged(frames), kept)
    second = corrected_track(track, two, _ranged(frames), kept)
    assert calls == correction_windows(one, N, CONFIG) + correction_windows([170], N, CONFIG)
    np.testing.assert_array_equal(first.joints[:100], second.joints[:100])


def test_a_joint_marked_hidden_is_no_anchor_and_a_stale_input_only_lays_over(run):
    frames, truth, track = run
    hidden = corrected_track(track, {100: {0: [10.0, 10.0, 0.0]}}, _ranged(frames))
    assert tuple(hidden.joints[100, 0, :3]) == (10.0, 10.0, 0.0)
    assert np.hypot(*(hidden.joints[99, 0, :2] - track.joints[99, 0, :2])) < 3.0
    from dataclasses import replace
    cut = replace(track, joints=track.joints[:150], provenance=track.provenance[:150])
    laid = corrected_track(cut, {100: {0: [*truth[100, 0], 1.0]}}, _ranged(frames))
    np.testing.assert_array_equal(laid.joints[99], cut.joints[99])
    assert laid.provenance[100, 0] == PROVENANCE.index("user")
    with pytest.raises(ValueError, match="joint 5"):
        corrected_track(track, {100: {5: [1.0, 1.0, 1.0]}}, _ranged(frames))


def test_the_studio_fuses_a_correction_into_the_frames_near_it(tmp_path):
    from pathlib import Path

    from kfstudio.evaluation.cases import trimmed
    from kfstudio.io.video import open_video
    from kfstudio.studio.serve import start

    sample = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
    video, _ = trimmed(sample, tmp_path / "clip", 40)
    server, st = start([str(video)], library=str(sample / "library.kfl"),
                       project=tmp_path / "p", port=0, workers=1, level="transfer")
    try:
        st.run_matcher().join()
        run = st.run_result
        assert run is not None and run.fusion_input is not None
        # the reference fuses the run's own inputs as the run did
        with open_video(video) as reader:
            def frames(a, b):
                return (reader[i] for i in range(a, b))
            np.testing.assert_allclose(corrected_reference(run, {}, frames).joints,
                                       run.joints, atol=1e-3)
        t = next(f for f in range(15, 30) if st.session.keyframe_at(f) is None)
        j = st.session.skeleton.joints.index("r_wrist")
        x, y = (float(v) for v in run.joints[t, j, :2] + (20.0, 0.0))
        st.session.edit("correct_joint", frame=t, joint=j, x=x, y=y)
        shown = st.corrected_now()
        assert tuple(shown.joints[t, j, :2]) == (x, y)
        assert shown.provenance[t, j] == PROVENANCE.index("user")
        pulled = shown.joints[t + 1, j, 0] - run.joints[t + 1, j, 0]
        assert pulled > 5.0, pulled  # the next frame follows the correction
        assert st.run_result is run  # the run's own track stays as it came
        exported = st.track_with_corrections()
        np.testing.assert_array_equal(exported.joints[t + 1], shown.joints[t + 1])
        st.session.undo()
        np.testing.assert_array_equal(st.corrected_now().joints, run.joints)
        st.session.redo()
        np.testing.assert_array_equal(st.corrected_now().joints, shown.joints)
        # a new run fuses the corrections made so far into its own track
        with st.lock:
            st.set_track(None)
        st.run_matcher().join()
        again = st.corrected_now()
        assert again is not st.run_result
        assert again.joints[t + 1, j, 0] - st.run_result.joints[t + 1, j, 0] > 5.0
    finally:
        st.close()
        server.stop()
