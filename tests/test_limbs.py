"""A tracked point stays near its parent and inside the image: against a plain loop on random
inputs, and a point whose support is lost is not put at the image's corner."""

from __future__ import annotations

import numpy as np
import pytest

from kfstudio.model import EdgeSet, Keyframe, Library, Skeleton
from kfstudio.track.limbs import LIMB_SLACK, MOVED_CONFIDENCE, keep_near_parents, parent_reach

RACKET = Skeleton(("hand", "butt", "head"), ((0, 1), (1, 2)), (-1, 0, 1), (0, 1, 2), (),
                  (0, 1, 2))


def _library(rng, n_keys=3) -> Library:
    ks = []
    for i in range(n_keys):
        joints = np.column_stack([rng.uniform(50, 150, (3, 2)), np.ones(3)])
        ks.append(Keyframe(f"k{i}", "upper", "v.mp4", i, (0, 0, 200, 200),
                           EdgeSet(np.zeros((4, 2)), np.zeros(4)), joints,
                           tuple(np.zeros(0, np.int64) for _ in range(3))))
    return Library(RACKET, tuple(ks))


def _reference(joints, library, size, free):
    out = np.array(joints, float)
    moved = np.zeros(out.shape[:2], bool)
    reach = LIMB_SLACK * parent_reach(library)
    for t in range(len(out)):
        for j in (0, 1, 2):  # parents come first in this skeleton
            p = RACKET.parents[j]
            if not free[t, j] or out[t, j, 2] <= 0:
                continue
            if p >= 0 and out[t, p, 2] > 0:
                d = out[t, j, :2] - out[t, p, :2]
                dist = float(np.hypot(*d))
                if dist > reach[j]:
                    out[t, j, :2] = out[t, p, :2] + d * reach[j] / dist
                    moved[t, j] = True
            x, y = out[t, j, :2]
            if not (0 <= x <= size[0] - 1 and 0 <= y <= size[1] - 1):
                out[t, j, :2] = np.clip(x, 0, size[0] - 1), np.clip(y, 0, size[1] - 1)
                moved[t, j] = True
            if moved[t, j]:
                out[t, j, 3] = min(out[t, j, 3], MOVED_CONFIDENCE)
    return out, moved


@pytest.mark.parametrize("seed", range(5))
def test_against_a_plain_loop(seed):
    rng = np.random.default_rng(seed)
    lib = _library(rng)
    joints = np.concatenate([rng.uniform(-100, 400, (30, 3, 2)),
                             (rng.random((30, 3, 1)) > 0.2).astype(float),
                             rng.uniform(0, 1, (30, 3, 1))], axis=2)
    free = rng.random((30, 3)) > 0.3
    got, moved = keep_near_parents(joints, lib, (320, 240), free)
    ref, ref_moved = _reference(joints, lib, (320, 240), free)
    np.testing.assert_allclose(got, ref)
    np.testing.assert_array_equal(moved, ref_moved)
    assert not moved[~free].any()


def test_no_point_far_from_its_parent_or_outside_the_image():
    rng = np.random.default_rng(7)
    lib = _library(rng)
    joints = np.zeros((4, 3, 4))
    joints[:, :, 2:] = 1
    joints[:, 0, :2] = 100, 100
    joints[:, 1, :2] = 120, 110
    joints[:, 2, :2] = 12, 5  # what a lost support gave: the image's top-left corner
    joints[3, 2, :2] = -50, 900
    out, moved = keep_near_parents(joints, lib, (320, 240))
    reach = parent_reach(lib)
    for t in range(4):
        assert np.hypot(*(out[t, 2, :2] - out[t, 1, :2])) <= LIMB_SLACK * reach[2] + 1e-9
        assert 0 <= out[t, 2, 0] <= 319 and 0 <= out[t, 2, 1] <= 239
    assert moved[:, 2].all() and (out[:, 2, 3] <= MOVED_CONFIDENCE).all()
    assert not moved[:, :2].any()
