"""The studio's views drawn from plain data, without a browser: the timeline (lanes, marks,
scales, click mapping) and the overlays (colours, joint markers, correspondence subset)."""

from __future__ import annotations

import numpy as np
import pytest

from kfstudio.studio import overlays, timeline
from kfstudio.studio.view import View


def _data(n=300, k=3):
    rng = np.random.default_rng(0)
    curves = rng.gamma(6, 1, (n, k))
    curves[100, 0] = 0.01  # frame 100 is far closer to key frame 0 than any other frame
    return timeline.TimelineData(
        n, curves, [f"key{i}" for i in range(k)], keyframe_frames=[10, 200],
        corrections=[50], detections=[(120, "forehand", -4.0)],
        confidence=np.linspace(0, 1, n))


def _column(lay, t):
    return int(round(float(lay.frame_x(t))))


def test_timeline_lanes_marks_and_scales():
    data = _data()
    img, lay = timeline.render(data)
    assert img.shape == (lay.height, timeline.WIDTH, 3) and img.dtype == np.uint8
    assert timeline.lanes_of(data) == ["key:0", "key:1", "key:2", "detections", "marks",
                                       "confidence"]
    mid = lambda i: lay.lane_top(i) + timeline.LANE_H // 2  # noqa: E731
    # the best frame of key frame 0 is the brightest column of its lane, in its robust z
    lane0 = img[mid(0), lay.x0 : lay.x1].astype(int).sum(axis=1)
    assert lay.frame_at(int(np.argmax(lane0)) + lay.x0 + 0.5) == 100  # a column's centre
    from kfstudio.track.recognise import robust_z

    want = timeline.z_colours(robust_z(data.curves[:, 0]))[100]
    assert tuple(img[mid(0), _column(lay, 100)]) == tuple(want)
    # the detection, key-frame and correction marks sit at their frames
    assert tuple(img[mid(3), _column(lay, 120)]) == timeline.MARK_DETECTION
    assert tuple(img[lay.lane_top(4) + 2, _column(lay, 10)]) == timeline.MARK_KEYFRAME
    assert tuple(img[lay.lane_top(4) + timeline.LANE_H - 2, _column(lay, 50)]) == \
        timeline.MARK_CORRECTION
    # confidence: red at the start, green at the end
    first, last = img[mid(5), lay.x0 + 1], img[mid(5), lay.x1 - 2]
    assert first[0] > 200 and first[1] < 80 and last[1] > 180 and last[0] < 80
    # each key frame's name swatch has its colour; the colour scale runs bright to dark
    assert tuple(img[mid(1), 8]) == timeline.key_colour(1)
    scale = img[lay.lane_top(0) : lay.lane_top(3) - timeline.GAP, lay.x1 + 14]
    assert scale[0].astype(int).sum() > scale[-1].astype(int).sum() + 300


def test_a_first_pass_dims_the_frames_it_filled_in():
    from dataclasses import replace

    data = _data()
    filled = np.ones(data.n_frames, bool)
    filled[::8] = False
    img, lay = timeline.render(replace(data, filled=filled))
    plain, _ = timeline.render(data)
    mid = lay.lane_top(5) + timeline.LANE_H // 2
    x_filled, x_tracked = _column(lay, 292), _column(lay, 296)
    assert img[mid, x_filled].astype(int).sum() < 0.5 * plain[mid, x_filled].astype(int).sum()
    assert tuple(img[mid, x_tracked]) == tuple(plain[mid, x_tracked])
    assert (img[lay.lane_top(0):lay.lane_top(5)] == plain[lay.lane_top(0):lay.lane_top(5)]).all()


def test_the_full_runs_progress_over_a_first_pass_is_a_bar_on_the_confidence_lane():
    from dataclasses import replace

    data = _data()
    filled = np.ones(data.n_frames, bool)
    filled[::8] = False
    refined = np.zeros(data.n_frames, bool)
    refined[:150] = True  # the first chunks of the full run are in
    first, lay = timeline.render(replace(data, filled=filled))
    img, _ = timeline.render(replace(data, filled=filled, refined=refined))
    top = lay.lane_top(5)
    assert tuple(img[top + 1, _column(lay, 40)]) == timeline.MARK_REFINED
    assert tuple(img[top + 1, _column(lay, 250)]) != timeline.MARK_REFINED
    below = top + timeline.REFINED_H  # the bar is the lane's top rows only
    assert (img[below:top + timeline.LANE_H] == first[below:top + timeline.LANE_H]).all()
    assert (img[:top] == first[:top]).all()


def test_timeline_without_results_draws_grey_lanes_and_no_confidence():
    data = timeline.TimelineData(40, np.full((40, 2), np.nan), ["a", "b"])
    img, lay = timeline.render(data)
    lane = img[lay.lane_top(0) + 5, lay.x0 : lay.x1]
    assert (lane == (55, 55, 60)).all()
    no_key = timeline.TimelineData(40, np.zeros((40, 0)), [])
    assert timeline.render(no_key)[1].n_lanes == 3


@pytest.mark.parametrize("n", [1, 2, 7, 750, 5000])
def test_timeline_click_maps_back_to_its_frame(n):
    lay = timeline.Layout(n, 5)
    for t in {0, n // 3, n - 1}:
        assert lay.frame_at(float(lay.frame_x(t))) == t
    assert lay.frame_at(lay.x0 - 1) is None and lay.frame_at(lay.x1) is None
    # through the scene: the studio's view places the timeline under the frame
    view = View(640, 360, n)
    view.set_timeline(lay)
    for t in {0, n // 2, n - 1}:
        x = float(view.frame_x(t))
        y = view.strip_top + view.strip_height / 2
        assert view.strip_frame((x, y, 0.0)) == t
    assert view.strip_frame((0.0, view.strip_top - 0.01, 0.0)) is None


def test_camera_fits_the_frame_and_timeline_into_any_viewport():
    view = View(640, 360, 100)
    view.set_timeline(timeline.Layout(100, 6))
    for aspect in (0.6, 1.0, 1.6, 2.4):
        (_, _, z), _ = view.camera_pose(aspect)
        half_h = -z * np.tan(0.15)  # FOV 0.3
        assert half_h * aspect >= 0.5 * 640 / 100  # the frame's width fits
        assert half_h >= 0.5 * (view.strip_top + view.strip_height + 1.8)  # and its height


def test_joint_colours_follow_provenance_and_confidence():
    assert overlays.joint_colour("keyframe") == overlays.PROVENANCE_COLOURS["keyframe"]
    assert overlays.joint_colour("user") == overlays.PROVENANCE_COLOURS["user"]
    assert overlays.joint_colour("matched", 1.0) == overlays.MATCHED_GOOD
    assert overlays.joint_colour("matched", 0.0) == overlays.MATCHED_DOUBT
    assert overlays.joint_colour("matched", float("nan")) == overlays.MATCHED_DOUBT
    shades = {overlays.joint_colour("matched", c) for c in np.linspace(0, 1, 101)}
    assert len(shades) == overlays.CONFIDENCE_SHADES + 1
    colours = {overlays.joint_colour(p) for p in ("keyframe", "user", "imported", "none")}
    assert len(colours | {overlays.MATCHED_GOOD, overlays.MATCHED_DOUBT}) == 6
    disk = overlays.disk_image((10, 200, 30))
    assert disk.shape == (32, 32, 4) and tuple(disk[16, 16]) == (10, 200, 30, 255)
    assert disk[0, 0, 3] == 0  # transparent outside the disk


def test_the_field_shows_one_joints_support_and_which_agree():
    from kfstudio.model import EdgeSet, Keyframe

    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 100, (40, 2))
    joints = np.zeros((14, 3))
    joints[6] = (50, 50, 1)
    support = tuple(np.arange(10) if j == 6 else np.zeros(0, np.int64) for j in range(14))
    kf = Keyframe(name="k", half="upper", source="v", frame=0, edges=EdgeSet(pts, np.zeros(40)),
                  joints=joints, box=(0, 0, 100, 100), support=support)
    frame_pts = pts + (5.0, -3.0)
    frame_pts[2] += (40, 40)  # one support point matched far off
    pairs = np.stack([np.arange(40), np.arange(40)], axis=1)
    seg, agree = overlays.field_pairs(kf, pairs, frame_pts, 6)
    assert seg.shape == (10, 2, 2) and agree.sum() == 9 and not agree[2]
    # the agreeing segments are the joint's displacement, from the key frame's points
    assert np.allclose(seg[agree, 1] - seg[agree, 0], (5.0, -3.0))
    assert np.allclose(seg[:, 0], pts[:10])
    assert overlays.field_pairs(kf, pairs, frame_pts, 0)[0].shape == (0, 2, 2)


def test_legend_names_every_colour():
    html = overlays.legend_html()
    for word in ("key frame", "matched, confident", "matched, doubtful", "corrected",
                 "imported", "silhouette", "edge points", "region"):
        assert word in html


def test_correspondence_arrows_have_heads_at_the_frame_point():
    from kfstudio.studio.overlays import with_arrowheads

    seg = np.array([[[0.0, 0.0], [10.0, 0.0]], [[5.0, 5.0], [5.0, 5.0]]])
    out, agree = with_arrowheads(seg, np.array([True, False]))
    assert out.shape == (6, 2, 2) and agree.tolist() == [True, False] * 3
    np.testing.assert_allclose(out[:2], seg)
    for h in (out[2], out[4]):  # the first arrow's two strokes start at its tip, point back
        np.testing.assert_allclose(h[0], [10.0, 0.0])
        assert h[1][0] < 10.0 and np.hypot(*(h[1] - h[0])) == pytest.approx(3.0)
    assert out[2][1][1] == pytest.approx(-out[4][1][1])
    np.testing.assert_allclose(out[3], [[5, 5], [5, 5]])  # no length, no head


def test_timeline_names_fit_and_detection_labels_never_overlap():
    long = "forehand_backswing_second_phase"
    data = _data()
    data.names[1] = long
    data.detections = [(120, "forehand_start", 1.0), (126, "forehand_start", 1.0),
                       (280, "forehand_start_of_a_long_name", 1.0)]
    img, lay = timeline.render(data)
    assert lay.x0 >= timeline._width(long) + 26  # the whole name has room
    top = lay.lane_top(3)  # the detections' lane
    lane = img[top : top + timeline.LANE_H]
    pink = np.all(lane == (255, 170, 170), axis=2).any(axis=0)  # label text columns
    x120, x126 = _column(lay, 120), _column(lay, 126)
    # the first label stays left of the second detection; the last ends before the scale
    assert not pink[x120 + 2 : x126].any() or pink[x120 + 2 : x126].nonzero()[0].max() < \
        x126 - x120 - 2
    assert not pink[lay.x1:].any()


def test_timeline_zooms_about_a_frame_pans_to_follow_and_maps_clicks_back():
    n = 300
    w = timeline.zoomed(None, n, 150, 0.5)
    assert w == (75, 225)
    w2 = timeline.zoomed(w, n, 200, 0.5)
    assert w2[1] - w2[0] == 75 and w2[0] <= 200 < w2[1]
    assert timeline.zoomed((0, 30), n, 5, 0.1) == (2, 22)  # at least 20, frame 5 kept in place
    assert timeline.zoomed(w, n, 150, 4.0) is None  # the whole video again
    assert timeline.following(w, n, 100) == w
    assert timeline.following(w, n, 290) == (150, 300)
    data = _data(n)
    data.window = w
    img, lay = timeline.render(data)
    assert (lay.start, lay.shown) == (75, 150)
    for t in (75, 100, 224):
        assert lay.frame_at(float(lay.frame_x(t))) == t
    assert not lay.visible(10) and lay.visible(75)
    # key frame 10 and the correction at 50 are outside the window: no tick for them (and
    # none drawn over the labels); key frame 200 has its tick
    marks = img[lay.lane_top(4) : lay.lane_top(4) + timeline.LANE_H]
    assert not np.all(marks == timeline.MARK_CORRECTION, axis=2).any()
    ticks = np.all(marks == timeline.MARK_KEYFRAME, axis=2).any(axis=0)
    assert ticks[_column(lay, 200)] and not ticks[lay.x0 - 40 : lay.x0].any()
    view = View(640, 360, n)
    view.set_timeline(lay)
    assert len(view.marker(10)) == 0  # outside the window: no marker
    seg = view.marker(100)
    axis = view.strip_top + lay.axis_y / lay.height * view.strip_height
    assert seg[0, 1, 1] == pytest.approx(axis)  # stops at the axis, above its numbers
    assert seg[0, 1, 1] < view.strip_top + view.strip_height


def test_timeline_plots_the_curves_the_stroke_score_and_the_depth_to_count():
    n = 200
    data = _data(n, 2)
    score = np.ones(n)
    score[120] = 0.4
    data.stroke_score, data.depth, data.plotted = score, 0.3, [0]
    img, lay = timeline.render(data)
    assert lay.plot_h == timeline.PLOT_H and lay.axis_y == lay.plot_top + lay.plot_h
    plot = img[lay.plot_top : lay.axis_y]
    white = np.all(plot == timeline.STROKE, axis=2)
    # the score's line at 1.0 across the plot, dipping at frame 120 to its detection's dot
    y1 = int(round(float(timeline.plot_y(lay, 1.0)))) - lay.plot_top
    assert white[y1, _column(lay, 40)] and white[y1, _column(lay, 180)]
    x = _column(lay, 120)
    y = int(round(float(timeline.plot_y(lay, 0.4)))) - lay.plot_top
    assert np.all(plot[y, x] == timeline.MARK_DETECTION)
    # the depth bar from 1.0 down by 0.3 at the plot's left
    y0 = int(round(float(timeline.plot_y(lay, 0.7)))) - lay.plot_top
    assert white[y0 + 1 : y1, lay.x0 + 4].all()
    # only key frame 0's curve is drawn (its colour, anti-aliased), not key frame 1's
    def near(area, colour):
        return (np.abs(area.astype(int) - colour).sum(axis=2) < 40).sum()

    assert near(plot, timeline.key_colour(0)) > 50 and near(plot, timeline.key_colour(1)) == 0
    # a run still filling the curves in (NaN: not computed yet) draws what it has
    data.curves[50:, :] = np.nan
    data.stroke_score = None
    img, lay = timeline.render(data)
    part = img[lay.plot_top : lay.axis_y]
    assert near(part[:, : _column(lay, 49) + 3], timeline.key_colour(0)) > 20
    assert near(part[:, _column(lay, 52):], timeline.key_colour(0)) == 0
    # without distances there is no plot
    empty = timeline.TimelineData(n, np.full((n, 2), np.nan), ["a", "b"])
    assert timeline.render(empty)[1].plot_h == 0


def test_the_readout_warns_where_the_finder_rarely_found_the_person():
    """Drawing._readout: the region's line, and where nothing anchors the region and the
    person finder found the person on fewer than the fit's FOUND_SHARE of the frames it
    searched, that the region is carried by motion (draw it or mark a key frame)."""
    from types import SimpleNamespace

    from kfstudio.studio.drawing import Drawing
    from kfstudio.track.region import REGION_SOURCES, Regions

    n = 40
    searched = np.arange(n) % 5 == 0
    source = np.full(n, REGION_SOURCES.index("tracked"), np.uint8)

    def readout(found_at):
        src = source.copy()
        src[found_at] = REGION_SOURCES.index("detected")
        analysis = SimpleNamespace(regions=Regions(np.zeros((n, 4)), src, np.ones(n),
                                                   searched=searched),
                                   results=SimpleNamespace(n_edges=np.ones((n, 2))))
        view = SimpleNamespace(reader=range(n), result=None, analysis=analysis,
                               detection_info={}, stroke={},
                               session=SimpleNamespace(keyframe_at=lambda t: None,
                                                       regions=lambda: {}))
        return Drawing._readout(view, 7, [])

    rare = readout([0])  # one of eight searched frames
    assert "region: tracked" in rare and "found the person on only 12%" in rare
    assert "draw it" in rare
    assert "found the person" not in readout([0, 5, 10, 15])  # half of them
