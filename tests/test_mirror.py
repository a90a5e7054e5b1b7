import numpy as np

from kfstudio.io.library import read_library
from kfstudio.model import Skeleton
from kfstudio.track.keyframes import mirror_keyframe, with_mirrors

from .test_library import FIXTURE


def test_mirror_reflects_points_and_swaps_left_and_right():
    lib = read_library(FIXTURE)
    sk = lib.skeleton
    k = lib.keyframes[0]
    m = mirror_keyframe(k, sk)
    axis = 0.5 * (k.box[0] + k.box[2])
    np.testing.assert_allclose(m.edges.points[:, 0], 2 * axis - k.edges.points[:, 0])
    np.testing.assert_allclose(np.mod(m.edges.angles + k.edges.angles, np.pi) % np.pi, 0,
                               atol=1e-12)
    rw, lw = sk.index("r_wrist"), sk.index("l_wrist")
    assert m.joints[lw, 0] == 2 * axis - k.joints[rw, 0]
    np.testing.assert_array_equal(m.support[lw], k.support[rw])
    np.testing.assert_array_equal(m.crop, k.crop[:, ::-1])
    assert m.mirrored and m.name.endswith("_mirrored")
    back = mirror_keyframe(m, sk)
    np.testing.assert_allclose(back.joints, k.joints)
    np.testing.assert_allclose(back.edges.points, k.edges.points)
    assert not back.mirrored


def test_with_mirrors_doubles_the_library_once():
    lib = read_library(FIXTURE)
    both = with_mirrors(lib)
    assert len(both.keyframes) == 2 * len(lib.keyframes)
    assert len(with_mirrors(both).keyframes) == len(both.keyframes)
    assert Skeleton.person().mirror[Skeleton.person().index("l_knee")] == \
        Skeleton.person().index("r_knee")
