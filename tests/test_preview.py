"""The first pass: every k-th frame tracked, the frames between filled in."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kfstudio.cli import main
from kfstudio.evaluation.cases import trimmed
from kfstudio.io.library import read_library
from kfstudio.io.track import read_track
from kfstudio.model import PROVENANCE, Skeleton, Track
from kfstudio.preview import PREVIEW_CONFIDENCE, filled, preview_frames
from kfstudio.track.metrics import pck

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def test_the_sampled_frames_are_every_kth_the_last_and_the_kept_ones():
    np.testing.assert_array_equal(preview_frames(20, 8), [0, 8, 16, 19])
    np.testing.assert_array_equal(preview_frames(20, 8, [5, 8, 30, -1]), [0, 5, 8, 16, 19])
    np.testing.assert_array_equal(preview_frames(1, 8), [0])
    with pytest.raises(ValueError, match="step"):
        preview_frames(10, 0)
    with pytest.raises(ValueError, match="one frame"):
        preview_frames(0, 4)


def _short(frames):
    """A track of the sampled frames: joint 0 moving 2 px a frame, joint 1 unseen on the
    middle sampled frame, key frame 1's distance no match on the last one."""
    sk = Skeleton.person()
    m, n_j = len(frames), len(sk.joints)
    joints = np.zeros((m, n_j, 4), np.float32)
    joints[:, :, 0] = 10 + 2 * np.asarray(frames)[:, None]
    joints[:, :, 1] = 50
    joints[:, :, 2:] = 1
    joints[1, 1, :] = 0  # unseen there: no position to interpolate towards
    prov = np.full((m, n_j), PROVENANCE.index("matched"), np.uint8)
    prov[0] = PROVENANCE.index("keyframe")
    prov[1, 1] = PROVENANCE.index("none")
    dist = np.column_stack([np.arange(m, dtype=np.float32), np.r_[np.ones(m - 1), np.inf]])
    chosen = np.column_stack([np.arange(m), np.zeros(m)]).astype(np.int32)
    meta = {"boxes": [[f, 0, f + 10, 20] for f in frames], "region_source": list(range(m)),
            "region_confidence": [0.5] * m, "empty_frames": [1],
            "fit": {"verdict": "fits", "per_frame": [1.0] * m}, "quads": [[None]] * m}
    return Track(sk, 25.0, "short", ("a", "b"), ("upper", "lower"), chosen,
                 dist.astype(np.float32), joints, prov, meta)


def test_filling_interpolates_between_sampled_frames_and_marks_them_less_sure():
    frames = np.array([0, 8, 16, 19])
    out = filled(_short(frames), frames, 20, 30.0, "v.mp4")
    assert out.n_frames == 20 and out.fps == 30.0 and out.video == "v.mp4"
    np.testing.assert_allclose(out.joints[:, 0, 0], 10 + 2 * np.arange(20), atol=1e-4)
    # joint 1 is unseen at frame 8: frames 1..15 interpolate between 0 and 16 where seen,
    # and the frames nearest to 8 take its unseen state
    assert out.joints[8, 1, 2] == 0 and out.provenance[8, 1] == PROVENANCE.index("none")
    assert out.joints[2, 1, 2] == 1
    np.testing.assert_allclose(out.joints[2, 1, 0], 14.0, atol=1e-4)
    assert out.joints[4, 0, 3] == pytest.approx(PREVIEW_CONFIDENCE)
    assert out.joints[8, 0, 3] == 1.0  # a sampled frame keeps its own
    assert (out.provenance[0] == PROVENANCE.index("keyframe")).all()
    assert (out.provenance[1:4, 0] == PROVENANCE.index("matched")).all()
    np.testing.assert_allclose(out.distances[4, 0], 0.5)
    assert np.isinf(out.distances[18:, 1]).all() and np.isfinite(out.distances[17, 1])
    assert out.chosen[3, 0] == 0 and out.chosen[5, 0] == 1
    assert len(out.meta["boxes"]) == 20 and out.meta["boxes"][4][0] == pytest.approx(4.0)
    assert len(out.meta["region_source"]) == 20 and out.meta["empty_frames"] == [8]
    assert "quads" not in out.meta and out.meta["preview"]["sampled"] == frames.tolist()
    with pytest.raises(ValueError, match="sampled"):
        filled(_short(frames), frames[:3], 20, 30.0, "v.mp4")


def test_the_first_pass_step_keeps_about_the_same_number_of_frames_for_any_length():
    from kfstudio.track.config import PREVIEW_EVERY, PREVIEW_FRAMES, preview_every

    assert preview_every(1) == preview_every(64) == PREVIEW_EVERY
    assert preview_every(750) == 16  # the sample
    for n in (750, 20_000, 108_000):  # 108,000: an hour at 30 fps
        assert n / preview_every(n) <= PREVIEW_FRAMES


def test_track_preview_from_the_cli_keeps_own_key_frames_and_tracks_the_rest(tmp_path,
                                                                           capsys):
    video, truth = trimmed(SAMPLE, tmp_path / "clip", 64)
    out = tmp_path / "p.kft"
    assert main(["track", str(video), "--library", str(SAMPLE / "library.kfl"), "--out",
                 str(out), "--preview", "8"]) == 0
    said = capsys.readouterr().out
    assert "preview: tracked" in said and "of 64 frames" in said
    t = read_track(out)
    lib = read_library(SAMPLE / "library.kfl")
    assert t.n_frames == 64
    sampled = t.meta["preview"]["sampled"]
    assert {38, 47, 53, 58} <= set(sampled) and set(range(0, 64, 8)) <= set(sampled)
    for k in lib.keyframes:  # the video's own key frames are where the user put them
        ids = list(lib.skeleton.upper if k.half == "upper" else lib.skeleton.lower)
        np.testing.assert_allclose(t.joints[k.frame, ids, :2], k.joints[ids, :2], atol=0.01)
        assert (t.provenance[k.frame, ids] == PROVENANCE.index("keyframe")).all()
    frames = np.arange(1, 64)
    assert pck(t.joints[frames], truth.joints[frames], truth.boxes[frames], 0.2,
               lib.skeleton.upper) > 0.85


def test_the_studio_shows_a_first_pass_before_matching_every_frame(tmp_path, monkeypatch):
    from kfstudio.analysis import cached_keyframes
    from kfstudio.io.cache import results_cache_dir
    from kfstudio.studio import matcher_job
    from kfstudio.studio.serve import start

    firsts = []
    real = matcher_job.preview

    def recorded(*args, **kwargs):
        out = real(*args, **kwargs)
        firsts.append(out[1])
        return out

    monkeypatch.setattr(matcher_job, "preview", recorded)
    video, _ = trimmed(SAMPLE, tmp_path / "clip", 40)
    server, st = start([str(video)], library=str(SAMPLE / "library.kfl"),
                       project=tmp_path / "p", port=0, workers=1, level="transfer")
    try:
        lib = st.session.pin_settings(st.library)
        assert cached_keyframes(video, lib, cache_dir=results_cache_dir()) == 0
        refined = []  # the refinement's progress as the full run's chunks come in
        curves = st.redraw_curves

        def counted():
            if st.refined is not None:
                refined.append(int(st.refined.sum()))
            curves()

        st.redraw_curves = counted
        st.run_matcher().join()
        assert len(firsts) == 1 and firsts[0].n_frames == 40
        assert "preview" in firsts[0].meta and "preview" not in st.result.meta
        assert refined and refined == sorted(refined) and refined[-1] == 40
        assert st.refined is None  # the full run is shown: nothing left to refine
        assert st.analysis is not None and st.result.joints.shape[0] == 40
        st.result = None  # as after a skeleton change: the cache holds the matches now
        st.run_matcher().join()
        assert len(firsts) == 1 and st.result is not None
    finally:
        st.close()
        server.stop()


def test_the_filled_analysis_reads_at_the_videos_frame_rate_and_detect_runs_on_it():
    from kfstudio.analysis import Analysis
    from kfstudio.detection import detect
    from kfstudio.preview import filled_analysis
    from kfstudio.track.pipeline import FrameResults
    from kfstudio.track.region import Regions

    lib = read_library(SAMPLE / "library.kfl")
    frames = np.arange(0, 97, 8)
    m, k = len(frames), len(lib.keyframes)
    rng = np.random.default_rng(0)
    dist = rng.uniform(1, 2, (m, k))
    dist[3, 1] = np.inf  # no match on one sampled frame
    own = rng.uniform(0.5, 1, (m, k))
    boxes = np.column_stack([frames, np.zeros(m), frames + 50.0, np.full(m, 100.0)])
    short = Analysis("short", 25.0 / 8, (320, 240), boxes, None,
                     FrameResults(dist, own, np.zeros((m, k, 14, 4)), np.full((m, 2), 30)),
                     (), Regions(boxes, np.zeros(m, np.uint8), np.linspace(0, 1, m)),
                     appearance=rng.uniform(0, 0.5, (m, k)))
    full = filled_analysis(short, frames, 97, 25.0, "v.mp4")
    assert full.results.distances.shape == (97, k) and full.fps == 25.0
    np.testing.assert_allclose(full.results.distances[frames[[0, 1, 2]], 0], dist[:3, 0])
    np.testing.assert_allclose(full.results.own_costs[4, 2], (own[0, 2] + own[1, 2]) / 2)
    assert np.isinf(full.results.distances[22:27, 1]).all()  # nearest sampled frame is 24
    np.testing.assert_allclose(full.boxes[4], [4, 0, 54, 100])
    assert full.appearance.shape == (97, k) and full.quads is None
    out = detect(full, lib)
    assert all(0 <= d["frame"] < 97 for d in out["detections"])
