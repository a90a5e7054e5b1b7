"""The fusion's motions kept between runs (``track.temporal.MotionMemo``, in the cache
``analysis._MotionMemo``): a run that takes them fuses exactly what a fresh one does, and
measures only the steps whose joints moved (the first measurement's at the joints given,
the later ones' at the smoothed joints on a grid, which an edit moves near itself only)."""

from __future__ import annotations

import cv2
import numpy as np

from kfstudio.analysis import _MotionMemo
from kfstudio.io.cache import ResultCache
from kfstudio.model import PROVENANCE
from kfstudio.track.temporal import FusionConfig, fuse_joints, joint_motions
from tests.test_fusion_spread import _ranged

N = 90
CONFIG = FusionConfig(track_frames=15)


class _Memo:
    def __init__(self):
        self.steps, self.puts, self.measured = {}, 0, []

    def get(self, t, points, height):
        return self.steps.get((t, points.tobytes(), height))

    def put(self, t, points, height, u, q):
        self.steps[(t, points.tobytes(), height)] = (u.copy(), q.copy())
        self.puts += 1
        self.measured.append(t)


def _inputs():
    rng = np.random.default_rng(2)
    big = cv2.GaussianBlur(rng.integers(0, 255, (500, 700)).astype(np.uint8), (5, 5), 1.5)
    frames = [cv2.warpAffine(big, np.float32([[1, 0, -0.7 * t], [0, 1, -0.3 * t]]),
                             (400, 300), borderMode=cv2.BORDER_REFLECT) for t in range(N)]
    truth = np.array([[200.0, 150.0], [230.0, 190.0]])[None] \
        - np.arange(N)[:, None, None] * np.array([0.7, 0.3])
    joints = np.zeros((N, 2, 4))
    joints[:, :, :2] = truth + rng.normal(0, 2.0, (N, 2, 2))
    joints[:, :, 2] = joints[:, :, 3] = 1.0
    prov = np.full((N, 2), PROVENANCE.index("matched"), np.uint8)
    prov[[0, -1]] = PROVENANCE.index("keyframe")
    boxes = np.tile([100.0, 50.0, 300.0, 250.0], (N, 1))
    return frames, joints, prov, boxes


def _fuse(frames, joints, prov, boxes, memo=None):
    out, sd = fuse_joints(lambda: iter(frames), joints, prov, boxes, CONFIG,
                          frame_range=_ranged(frames), motions=memo)
    return out, sd


def test_kept_motions_fuse_exactly_as_measured_ones():
    frames, joints, prov, boxes = _inputs()
    memo = _Memo()
    fresh = _fuse(frames, joints, prov, boxes)
    first = _fuse(frames, joints, prov, boxes, memo)
    # both measurements of every step (where the smoothed joints are the given ones on the
    # grid, as at the anchored first frame, the step is found again)
    assert N - 1 < memo.puts <= 2 * (N - 1)
    for a, b in zip(fresh, first, strict=True):
        np.testing.assert_array_equal(a, b)
    again = _fuse(frames, joints, prov, boxes, memo)
    for a, b in zip(fresh, again, strict=True):
        np.testing.assert_array_equal(a, b)
    edited = joints.copy()
    edited[40:46, 0, :2] += 6.0  # the matcher elsewhere on six frames
    memo.puts, memo.measured = 0, []
    again = _fuse(frames, edited, prov, boxes, memo)
    # the first measurement of those six steps, and the later ones near them only (the old
    # rule measured every later step again: 6 + 89)
    assert 6 < memo.puts < 6 + (N - 1) - 20
    assert min(memo.measured) > 5 and max(memo.measured) < N - 6
    for a, b in zip(_fuse(frames, edited, prov, boxes), again, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_cache_keeps_the_motions_of_several_runs(tmp_path):
    frames, joints, prov, boxes = _inputs()
    video = tmp_path / "v.mp4"
    video.write_bytes(b"not decoded here")
    cache = ResultCache(tmp_path / "cache", video)
    memo = _MotionMemo(cache, CONFIG, N)
    first = _fuse(frames, joints, prov, boxes, memo)
    memo.save()
    edited = joints.copy()
    edited[10:12] += 3.0
    memo = _MotionMemo(cache, CONFIG, N)
    assert N - 1 < len(memo.steps) <= 2 * (N - 1)
    _fuse(frames, edited, prov, boxes, memo)
    assert 2 < memo.added < 2 + (N - 1) - 20  # those two steps, and later ones near them
    memo.save()
    # back to the first joints (an undo): every step is in the cache, nothing is measured
    memo = _MotionMemo(cache, CONFIG, N)
    back = _fuse(frames, joints, prov, boxes, memo)
    assert memo.added == 0
    np.testing.assert_array_equal(back[0], first[0])
    # other parameters: other motions, none taken
    assert _MotionMemo(cache, FusionConfig(ring=0.02), N).steps == {}


def test_motions_read_only_the_frames_of_the_steps_they_measure():
    frames, joints, _, boxes = _inputs()
    points, heights = joints[:, :, :2], boxes[:, 3] - boxes[:, 1]
    memo = _Memo()
    u, q = joint_motions(iter(frames), points, heights, CONFIG, memo)
    for t in (20, 21, 60):  # three steps no longer kept
        del memo.steps[(t, points[t].tobytes(), heights[t])]
    log = []
    u2, q2 = joint_motions(iter([]), points, heights, CONFIG, memo, _ranged(frames, log))
    assert log == [(20, 23), (60, 62)]  # frames 20-22 and 60-61, nothing else
    np.testing.assert_array_equal(u, u2)
    np.testing.assert_array_equal(q, q2)
