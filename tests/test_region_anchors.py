"""A key frame added where the region was right anchors nothing: it is matched alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kfstudio.track.region import REANCHOR, anchoring_frames

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def test_anchoring_frames_fixed_at_the_first_run_then_only_where_the_region_missed():
    regions = np.tile([100.0, 50.0, 200.0, 250.0], (10, 1))  # 200 px tall
    near = np.array([102.0, 48.0, 199.0, 252.0])  # 2 px off: within REANCHOR x 200
    far = regions[0] + [0.0, 0.0, 0.0, REANCHOR * 200 + 1]
    own = {1: near, 4: near, 6: far}
    assert anchoring_frames(own, None, regions) == {1, 4, 6}  # the first run: all
    assert anchoring_frames(own, {1}, None) == {1, 4, 6}  # no run to compare with
    assert anchoring_frames(own, {1}, None, seen={1, 4}) == {1, 6}  # 4 was left out before
    moved = {**own, 4: far}  # the user moved 4's box: judged again
    assert anchoring_frames(moved, {1}, regions, seen={1, 4}) == {1, 4, 6}
    assert anchoring_frames(own, {1}, regions) == {1, 6}  # 4 was where the region was
    assert anchoring_frames({4: near}, {1, 4}, regions) == {4}  # 1 is no key frame now
    assert anchoring_frames({12: near}, set(), regions) == {12}  # not a frame of that run


def test_a_key_frame_added_in_the_studio_where_the_region_was_right_is_matched_alone(tmp_path):
    from kfstudio.evaluation.cases import trimmed
    from kfstudio.studio.serve import start

    video, truth = trimmed(SAMPLE, tmp_path / "clip", 60)

    def studio():
        return start([str(video)], library=str(SAMPLE / "library.kfl"),
                     project=tmp_path / "p", port=0, workers=1, level="transfer")

    server, st = studio()
    own = {38, 47, 53, 58}  # the sample's key frames' frames
    try:
        st.run_matcher().join()
        first = st.analysis
        assert st.session.region_anchors() == (own, own)
        joints = [[float(x), float(y), float(v > 0)] for x, y, v in truth.joints[50]]
        st.session.edit("add_keyframe", frame=50, name="added", half="upper", joints=joints)
        st.run_matcher().join()
        assert st.analysis.recomputed == ("added",)  # the others' matches from the cache
        np.testing.assert_array_equal(st.analysis.boxes, first.boxes)
        assert st.session.region_anchors() == (own, own | {50})
        from kfstudio.studio.matcher_job import run_summary

        said = run_summary(st.analysis, st.library, {}, 0, unanchored=1)
        assert "1 key frame left the region as it was" in said
    finally:
        st.close()
        server.stop()
    # reopened: the key frame left out stays out (nothing is matched again)
    server, st = studio()
    try:
        st.run_matcher().join()
        assert st.analysis.recomputed == ()
        np.testing.assert_array_equal(st.analysis.boxes, first.boxes)
        # a key frame the region misses (its joints 60 px lower) anchors it
        low = [[x, y + 60.0, v] for x, y, v in joints]
        st.session.edit("add_keyframe", frame=20, name="low", half="upper", joints=low)
        st.run_matcher().join()
        assert st.session.region_anchors()[0] == own | {20}
        assert not np.array_equal(st.analysis.boxes[20], first.boxes[20])
    finally:
        st.close()
        server.stop()
