import cv2
import numpy as np
import pytest

from kfstudio.shape import edges_from_image, edges_from_mask, edges_from_polyline, region_box
from kfstudio.synth.outline import REST_ANGLES, joint_positions


def _figure_mask(size=(300, 240)):
    mask = np.zeros(size, np.uint8)
    pos = joint_positions(REST_ANGLES, origin=(120.0, 150.0))
    from kfstudio.synth.outline import LIMBS

    for a, b, r in LIMBS:
        cv2.line(mask, tuple(np.round(pos[a]).astype(int)), tuple(np.round(pos[b]).astype(int)),
                 1, int(2 * r))
    return mask


def test_mask_contours_give_a_person_sized_edge_set():
    mask = _figure_mask()
    e = edges_from_mask(mask)
    assert 100 <= len(e) <= 220
    ys, xs = np.nonzero(mask)
    assert e.points[:, 0].min() >= xs.min() - 1 and e.points[:, 1].max() <= ys.max() + 1
    assert e.part is not None


def test_mask_with_a_hole_has_inner_contour():
    mask = np.zeros((100, 100), np.uint8)
    mask[10:90, 10:90] = 1
    mask[40:60, 40:60] = 0
    e = edges_from_mask(mask)
    assert len(np.unique(e.part)) == 2


def test_image_edges_follow_the_boundary_and_tangents_are_smooth():
    img = np.zeros((200, 200), np.uint8)
    cv2.circle(img, (100, 100), 60, 255, -1)
    e = edges_from_image(img, step=4)
    r = np.hypot(*(e.points - 100).T)
    assert np.all(np.abs(r - 60) < 2.5)
    # tangent of a circle is perpendicular to the radius
    radial = np.arctan2(e.points[:, 1] - 100, e.points[:, 0] - 100)
    err = np.abs(np.mod(e.angles - radial - np.pi / 2 + np.pi / 2, np.pi) - np.pi / 2)
    assert np.median(err) < np.deg2rad(6)
    # each edge pixel is taken once even though findContours walks open edges twice
    assert len(np.unique(np.round(e.points), axis=0)) >= 0.95 * len(e)


def test_region_halves():
    assert region_box((0, 0, 10, 20), "upper") == (0, 0, 10, 10)
    assert region_box((0, 0, 10, 20), "lower") == (0, 10, 10, 20)
    with pytest.raises(ValueError, match="unknown region"):
        region_box((0, 0, 1, 1), "left")
    img = np.zeros((100, 100), np.uint8)
    cv2.rectangle(img, (20, 20), (80, 80), 255, -1)
    upper = edges_from_image(img, (10, 10, 90, 90), region="upper")
    assert len(upper) and upper.points[:, 1].max() <= 50


def test_polyline_resampling():
    square = [[0, 0], [40, 0], [40, 40], [0, 40]]
    e = edges_from_polyline(square, step=4)
    assert len(e) == 40
    on_top = (e.points[:, 1] == 0) & (e.points[:, 0] < 40)  # the corner starts the next side
    np.testing.assert_allclose(e.angles[on_top], 0.0)
    with pytest.raises(ValueError, match="shape"):
        edges_from_polyline([1, 2, 3])
    assert len(edges_from_polyline([[1, 1]])) == 0


@pytest.mark.parametrize("scale", [1, 3])
def test_auto_step_keeps_about_the_target_number_of_points(scale):
    img = np.zeros((120 * scale, 120 * scale), np.uint8)
    cv2.circle(img, (60 * scale, 60 * scale), 40 * scale, 255, -1)
    fixed = edges_from_image(img, step=4)
    auto = edges_from_image(img, step="auto", target=150)
    assert 100 <= len(auto) <= 160
    if scale == 1:
        assert len(fixed) < 70  # a fixed step gives too few points on a small figure


def test_edge_tracing_and_sampling_equal_their_chain_by_chain_references():
    from kfstudio.evaluation.cases import SAMPLE
    from kfstudio.io import open_video
    from kfstudio.shape import edges as E

    with open_video(SAMPLE / "video.mp4") as video:
        images = [video[t] for t in (0, 150, 400, 700)]
    rng = np.random.default_rng(2)
    images.append(rng.integers(0, 255, (90, 130, 3), np.uint8))  # noise: many short chains
    images.append(np.zeros((40, 40, 3), np.uint8))  # no edge at all
    for image in images:
        for box in (None, (100, 40, 380, 340)):
            for region in ("whole", "upper", "lower"):
                got = E.edge_chains(image, box, region=region)
                want = E.edge_chains_reference(image, box, region=region)
                assert len(got) == len(want)
                for a, b in zip(got, want, strict=True):
                    np.testing.assert_array_equal(a, b)
                for step in (1, 3, 4):
                    e, r = E.edges_from_chains(got, step), E.edges_from_chains_reference(want, step)
                    np.testing.assert_array_equal(e.points, r.points)
                    np.testing.assert_array_equal(e.angles, r.angles)
    # chains of one or two pixels (shorter than the smoothing's reach)
    short = [np.array([[5, 5]]), np.array([[1, 1], [2, 2]]), np.array([[9, 3], [9, 4], [9, 5]])]
    e, r = E.edges_from_chains(short, 1), E.edges_from_chains_reference(short, 1)
    np.testing.assert_array_equal(e.points, r.points)
    np.testing.assert_array_equal(e.angles, r.angles)
