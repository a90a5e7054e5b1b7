import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from kfstudio.analysis import analyse, track
from kfstudio.cli import main
from kfstudio.detection import detect
from kfstudio.io import read_truth
from kfstudio.io.library import read_library
from kfstudio.io.track import read_track
from kfstudio.track.metrics import pck
from kfstudio.track.pipeline import PipelineOptions
from kfstudio.track.recognise import score_detections


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """Ten seconds with three forehands and a library from the first one."""
    out = tmp_path_factory.mktemp("pipeline")
    assert main(["synth", "--out", str(out), "--seconds", "10", "--seed", "5",
                 "--strokes", "F,B,F,F", "--size", "400x300"]) == 0
    truth = read_truth(out / "truth.json")
    start = int(truth.events[0][0])
    specs = []
    for half, prefix in (("upper", "forehand"), ("lower", "lower")):
        for name, off in (("start", 0), ("backswing", 9), ("contact", 15), ("follow", 20)):
            specs += ["--keyframe", f"{prefix}_{name}:{start + off}:{half}"]
    assert main(["library", "make", str(out / "video.mp4"), "--truth", str(out / "truth.json"),
                 "--masks", str(out / "masks.npz"), *specs, "--out", str(out / "lib.kfl")]) == 0
    return out


@pytest.fixture(scope="module")
def analysed(clip):
    library = read_library(clip / "lib.kfl")
    result = analyse(clip / "video.mp4", library, PipelineOptions(), workers=2,
                     cache_dir=clip / "cache")
    return library, result


def test_tracking_follows_the_truth(clip, analysed):
    library, result = analysed
    truth = read_truth(clip / "truth.json")
    # its own key frames anchor the regions: they are not fitted to the key frames' look
    assert result.regions.fitted is None and result.fit_appearance is None
    t = track(result, library)
    assert "region_fit" not in t.meta
    assert t.joints.shape == (truth.n_frames, 14, 4)
    upper = pck(t.joints, truth.joints, truth.boxes, 0.2, library.skeleton.upper)
    lower = pck(t.joints, truth.joints, truth.boxes, 0.2, library.skeleton.lower)
    # copying the nearest key frame's joints without transfer is the floor to beat
    copy = t.joints.copy()
    for h, ids in ((0, library.skeleton.upper), (1, library.skeleton.lower)):
        ch = t.chosen[:, h]
        copy[:, list(ids), :3] = np.stack([library.keyframes[c].joints for c in ch])[:, list(ids)]
    floor = pck(copy, truth.joints, truth.boxes, 0.2, library.skeleton.upper)
    assert upper > 0.8 and lower > 0.9
    assert upper > floor
    assert set(np.unique(t.provenance)) <= {1, 2}
    assert (t.provenance[int(library.keyframes[0].frame)] == 1).any()


def test_detection_finds_the_forehands(clip, analysed):
    library, result = analysed
    truth = read_truth(clip / "truth.json")
    out = detect(result, library)
    found = [d["frame"] for d in out["detections"]]
    score = score_detections(found, truth.event_frames("forehand_start"))
    assert score["recall"] >= 2 / 3 and score["precision"] >= 0.5
    assert set(out["curves"]) == set(library.names())
    assert len(out["curves"]["forehand_start"]) == truth.n_frames


def test_cache_recomputes_only_the_edited_key_frame(clip, analysed):
    from dataclasses import replace

    from kfstudio.model import Library

    library, first = analysed
    again = analyse(clip / "video.mp4", library, PipelineOptions(), cache_dir=clip / "cache")
    assert again.recomputed == ()
    np.testing.assert_array_equal(again.results.distances, first.results.distances)
    k = library.keyframes[1]
    joints = k.joints.copy()
    joints[:, 0] += 1.0
    edited = Library(library.skeleton, (library.keyframes[0], replace(k, joints=joints),
                                        *library.keyframes[2:]))
    third = analyse(clip / "video.mp4", edited, PipelineOptions(), cache_dir=clip / "cache")
    assert third.recomputed == (k.name,)
    # the edited key frame matched alone gives what a run of the whole library gives
    fresh = analyse(clip / "video.mp4", edited, PipelineOptions(), workers=2)
    np.testing.assert_array_equal(third.results.distances, fresh.results.distances)
    np.testing.assert_array_equal(third.results.joints, fresh.results.joints)
    np.testing.assert_array_equal(third.results.n_edges, fresh.results.n_edges)


def test_kept_frame_histograms_match_an_edited_key_frame_as_a_fresh_run(clip, analysed,
                                                                          tmp_path):
    """The studio keeps the frames' type histograms: the edited key frame is matched from
    them and gives exactly what a fresh run of the whole library gives."""
    from dataclasses import replace

    from kfstudio.model import Library

    library, first = analysed
    cache = tmp_path / "kept"
    kept = analyse(clip / "video.mp4", library, PipelineOptions(), workers=2, cache_dir=cache,
                   keep_histograms=True)
    np.testing.assert_array_equal(kept.results.distances, first.results.distances)
    assert list(cache.glob("*/hist-*.npz"))
    k = library.keyframes[2]
    edited = Library(library.skeleton, (*library.keyframes[:2], replace(
        k, edges=replace(k.edges, points=k.edges.points + 1.0)), *library.keyframes[3:]))
    again = analyse(clip / "video.mp4", edited, PipelineOptions(), workers=2, cache_dir=cache,
                    keep_histograms=True)
    assert again.recomputed == (k.name,)
    fresh = analyse(clip / "video.mp4", edited, PipelineOptions(), workers=2)
    for field in ("distances", "own_costs", "joints", "n_edges"):
        np.testing.assert_array_equal(getattr(again.results, field),
                                      getattr(fresh.results, field))


def test_a_moved_joint_is_transferred_again_without_matching(clip, analysed):
    """A joint moved without changing what the matching uses (the edges, the pruning's
    quadrangle sides) keeps the key frame's cached matches; its joints are transferred
    again from the cached correspondences and equal a fresh run's exactly."""
    from dataclasses import replace

    from kfstudio.model import Library
    from kfstudio.track.bodytrack import prunable_sides

    library, first = analysed
    opts = PipelineOptions()
    i = 1  # an upper key frame
    k = library.keyframes[i]
    assert k.half == "upper"
    joints = k.joints.copy()
    joints[library.skeleton.index("r_wrist"), :2] += (6.0, -4.0)
    moved = replace(k, joints=joints)
    tol = opts.prune_tolerance
    assert np.array_equal(prunable_sides(moved, library.skeleton, tol),
                          prunable_sides(k, library.skeleton, tol))  # what matching uses
    lower = next(j for j, x in enumerate(library.keyframes) if x.half == "lower")
    lj = library.keyframes[lower].joints.copy()
    lj[:, :2] += 3.0  # the lower half is not pruned: any joint moves only the transfer
    kfs = list(library.keyframes)
    kfs[i], kfs[lower] = moved, replace(kfs[lower], joints=lj)
    edited = Library(library.skeleton, tuple(kfs))
    stages = {}
    again = analyse(clip / "video.mp4", edited, opts, cache_dir=clip / "cache",
                    progress=lambda stage, done, total: stages.__setitem__(stage, total))
    assert again.recomputed == () and stages.get("match", 0) == 0
    assert set(again.retransferred) == {k.name, library.keyframes[lower].name}
    fresh = analyse(clip / "video.mp4", edited, opts, workers=2)
    np.testing.assert_array_equal(again.results.joints, fresh.results.joints)
    np.testing.assert_array_equal(again.results.distances, fresh.results.distances)
    w = library.skeleton.index("r_wrist")
    assert not np.array_equal(again.results.joints[:, i, w], first.results.joints[:, i, w])
    # the next run finds the new joints in the cache; going back finds the old ones again
    assert analyse(clip / "video.mp4", edited, opts, cache_dir=clip / "cache").retransferred \
        == ()
    back = analyse(clip / "video.mp4", library, opts, cache_dir=clip / "cache")
    assert back.recomputed == ()
    np.testing.assert_array_equal(back.results.joints, first.results.joints)
    # edges are what matching uses: a key frame with other edges is matched again
    shifted = replace(k, edges=replace(k.edges, points=k.edges.points + 1.0))
    other = Library(library.skeleton, (library.keyframes[0], shifted, *library.keyframes[2:]))
    assert analyse(clip / "video.mp4", other, opts,
                   cache_dir=clip / "cache").recomputed == (k.name,)


def test_a_joint_added_to_the_skeleton_is_transferred_from_the_cached_matches(clip, analysed):
    """A new skeleton point (placed on every key frame, on the legs) changes no match of the
    lower body (which is not pruned): those key frames are transferred again on the new
    skeleton, as a fresh run does; the upper ones are matched again (their pruning depends
    on the head/body trackers' reference key frame, whose joints changed)."""
    from dataclasses import replace

    from kfstudio.model import Library, Skeleton

    library, first = analysed
    sk = library.skeleton
    n = len(sk.joints)
    knee = sk.index("r_knee")
    bigger = Skeleton((*sk.joints, "r_pad"), (*sk.edges, (knee, n)), (*sk.parents, knee),
                      sk.upper, (*sk.lower, n), (*sk.mirror, n))
    kfs = []
    for k in library.keyframes:
        j = np.vstack([k.joints, k.joints[knee] + (0.0, 4.0, 0.0)])
        support = (*k.support, k.support[knee] if k.half == "lower" else np.zeros(0, np.int64))
        kfs.append(replace(k, joints=j, support=support,
                           patches=None if k.patches is None else
                           np.concatenate([k.patches, k.patches[knee:knee + 1]])))
    grown = Library(bigger, tuple(kfs))
    opts = PipelineOptions()
    again = analyse(clip / "video.mp4", grown, opts, cache_dir=clip / "cache")
    assert set(again.recomputed) == set(library.names("upper"))
    assert set(again.retransferred) == set(library.names("lower"))
    assert again.results.joints.shape[2] == n + 1
    fresh = analyse(clip / "video.mp4", grown, opts, workers=2)
    np.testing.assert_array_equal(again.results.joints, fresh.results.joints)
    np.testing.assert_array_equal(again.results.joints[:, :, :n], first.results.joints)


def test_a_new_anchor_recomputes_only_the_frames_whose_region_moved(clip, analysed):
    library, first = analysed
    truth = read_truth(clip / "truth.json")
    t = 200  # far from the key frames: the region there is tracked or detected
    x0, y0, x1, y1 = truth.boxes[t]
    box = (x0 + 12.0, y0, x1 + 12.0, y1)  # the user's box, off by 12 px
    stages = {}
    again = analyse(clip / "video.mp4", library, PipelineOptions(), cache_dir=clip / "cache",
                    user_boxes={t: box},
                    progress=lambda stage, done, total: stages.__setitem__(stage, total))
    assert again.regions.source_names()[t] == "user"
    moved = (again.boxes != first.boxes).any(axis=1)
    # an anchor reaches as far as the flow carries it; frames held by the key frames stay
    assert moved[t] and 0 < moved.sum() < len(moved)
    same = (again.quads == first.quads) | (np.isnan(again.quads) & np.isnan(first.quads))
    quads = ~same.reshape(len(moved), -1).all(axis=1)  # a region absent in both is unchanged
    # only those frames were matched again: by the pruned (upper) key frames where the region
    # or the quadrangles moved, by the others where the region moved (one pass when equal)
    both, boxes_only = moved | quads, moved
    expected = both.sum() + (0 if (both == boxes_only).all() else boxes_only.sum())
    assert stages["match"] == expected
    fresh = analyse(clip / "video.mp4", library, PipelineOptions(), user_boxes={t: box})
    np.testing.assert_allclose(again.boxes, fresh.boxes)
    np.testing.assert_allclose(again.results.distances, fresh.results.distances)
    np.testing.assert_allclose(again.results.joints, fresh.results.joints)


def test_the_chain_pass_in_processes_equals_one_process(clip, analysed):
    from dataclasses import replace

    library, result = analysed
    result = replace(result, cache_dir=None)  # computed, not read from the cache
    stages = []
    one = track(result, library, level="full", fuse=False)
    two = track(result, library, level="full", fuse=False, workers=2,
                progress=lambda stage, done, total: stages.append((stage, done, total)))
    np.testing.assert_array_equal(one.joints, two.joints)
    assert stages and stages[-1][0] == "chain" and stages[-1][1] == stages[-1][2]


def test_cli_track_with_boxes_reports_the_region(clip, tmp_path, capsys):
    truth = read_truth(clip / "truth.json")
    boxes = tmp_path / "boxes.csv"
    boxes.write_text("frame,x0,y0,x1,y1\n" + "".join(
        f"{t},{','.join(str(v) for v in truth.boxes[t])}\n" for t in (100, 180)))
    kft = tmp_path / "t.kft"
    assert main(["track", str(clip / "video.mp4"), "--library", str(clip / "lib.kfl"),
                 "--cache", str(clip / "cache"), "--boxes", str(boxes), "--localise",
                 "transfer", "--out", str(kft)]) == 0
    out = capsys.readouterr().out
    assert "region: " in out and "user 2" in out and "frames without edge points" in out
    t = read_track(kft)
    assert t.meta["region_source"][100] == "user" and t.meta["fused"] is True
    assert len(t.meta["region_confidence"]) == t.n_frames
    boxes.write_text("frame,x0,y0,x1,y1\n999,0,0,10,10\n")
    assert main(["track", str(clip / "video.mp4"), "--library", str(clip / "lib.kfl"),
                 "--boxes", str(boxes), "--out", str(kft)]) == 2
    assert "beyond the video's 250 frames" in capsys.readouterr().err


def test_cli_track_export_and_formats(clip, tmp_path):
    pytest.importorskip("pycocotools")
    from pycocotools.coco import COCO

    kft = tmp_path / "t.kft"
    args = ["--library", str(clip / "lib.kfl"), "--cache", str(clip / "cache")]
    assert main(["track", str(clip / "video.mp4"), *args, "--out", str(kft)]) == 0
    t = read_track(kft)
    assert t.n_frames == 250
    assert main(["detect", str(clip / "video.mp4"), *args, "--out", str(tmp_path / "d.json")]) == 0
    det = json.loads((tmp_path / "d.json").read_text())
    assert {"detections", "curves"} <= set(det)
    for fmt, name in (("coco", "c.json"), ("cvat", "c.xml"), ("csv", "c.csv")):
        assert main(["export", str(kft), "--format", fmt, "--out", str(tmp_path / name)]) == 0
    coco = COCO(str(tmp_path / "c.json"))
    cat = coco.loadCats(coco.getCatIds())[0]
    assert len(cat["keypoints"]) == 14 and min(min(e) for e in cat["skeleton"]) == 1
    img = coco.loadImgs(coco.getImgIds())[10]
    assert img["frame_index"] == 9 or img["frame_index"] == img["id"] - 1
    ann = coco.loadAnns(coco.getAnnIds(imgIds=[img["id"]]))[0]
    assert len(ann["keypoints"]) == 42 and ann["attributes"]["track_id"] == 1
    assert ann["num_keypoints"] == sum(v > 0 for v in ann["keypoints"][2::3])
    root = ET.parse(tmp_path / "c.xml").getroot()
    assert root.find("version").text == "1.1"
    label = root.find("meta/task/labels/label")
    assert label.find("type").text == "skeleton" and "data-node-from" in label.find("svg").text
    skeletons = root.findall("track/skeleton")
    assert len(skeletons) == 250
    assert {s.get("keyframe") for s in skeletons} == {"0", "1"}
    assert len(skeletons[0].findall("points")) == 14
    rows = (tmp_path / "c.csv").read_text().splitlines()
    assert rows[0] == "frame,joint,x,y,visible,confidence,source" and len(rows) == 1 + 250 * 14


def test_bad_inputs_exit_with_a_message(tmp_path, capsys):
    assert main(["library", "info", str(tmp_path / "none.kfl")]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "bad.kfl").write_text("not a zip")
    assert main(["library", "info", str(tmp_path / "bad.kfl")]) == 2
    assert "not a kfstudio library" in capsys.readouterr().err
    assert main(["track", str(tmp_path / "none.mp4"), "--library", str(tmp_path / "bad.kfl"),
                 "--out", str(tmp_path / "x.kft")]) == 2


def test_distance_matrices(clip, analysed, tmp_path):
    from kfstudio.detection import distance_matrix

    library, result = analysed
    own = distance_matrix(clip / "video.mp4", result, library, range(20, 30))
    assert own.shape == (10, 10)
    # fast mode samples the frame side, so a frame matches itself well but not exactly
    assert np.mean(np.diag(own) <= np.median(own, axis=0)) >= 0.8
    assert np.isfinite(own).all() and (own >= 0).all()
    keys = distance_matrix(clip / "video.mp4", result, library, range(20, 30),
                           against="keyframes")
    np.testing.assert_array_equal(keys, result.results.distances[20:30])
    out = tmp_path / "m.npy"
    assert main(["matrix", str(clip / "video.mp4"), "--library", str(clip / "lib.kfl"),
                 "--cache", str(clip / "cache"), "--frames", "0:6", "--out", str(out)]) == 0
    assert np.load(out).shape == (6, 6)


def test_localisation_levels_and_learnt_parameters(clip, analysed, tmp_path):
    from kfstudio.io.params import read_params

    library, result = analysed
    truth = read_truth(clip / "truth.json")
    sk = library.skeleton
    assert result.quads is not None and result.quads.shape == (truth.n_frames, 2, 4, 2)
    plain = analyse(clip / "video.mp4", library, PipelineOptions(prune=False), workers=2,
                    cache_dir=clip / "cache")
    assert plain.quads is None
    figs = {}
    for level, a in (("transfer", plain), ("prune", result), ("full", result)):
        t = track(a, library, level=level)
        assert t.meta["localise"] == level
        figs[level] = pck(t.joints, truth.joints, truth.boxes, 0.2, sk.upper)
    assert figs["full"] >= figs["transfer"] - 0.02, figs
    # key frames' own joints survive every level
    t = track(result, library, level="full")
    f = library.keyframes[0].frame
    np.testing.assert_allclose(t.joints[f, list(sk.upper), :2],
                               library.keyframes[0].joints[list(sk.upper), :2], atol=1e-4)
    # learning from the clip itself (key frames at four phases of its first stroke)
    out = tmp_path / "params.json"
    folder = tmp_path / "gt"
    folder.mkdir()
    for name in ("video.mp4", "truth.json", "masks.npz"):
        (folder / name).symlink_to(clip / name)
    assert main(["learn", str(folder), "--out", str(out), "--workers", "1"]) == 0
    learnt = read_params(out)
    assert 0 < learnt.gamma < 0.5 and 0 < learnt.rho < 1
    assert {"r_wrist", "r_elbow", "head"} <= set(learnt.link_sigma)
    kft = tmp_path / "t.kft"
    assert main(["track", str(clip / "video.mp4"), "--library", str(clip / "lib.kfl"),
                 "--cache", str(clip / "cache"), "--params", str(out), "--localise", "chain",
                 "--out", str(kft)]) == 0
    assert read_track(kft).meta["localise"] == "chain"


def test_a_key_frame_of_another_video_with_the_same_name_is_not_taken_as_own(clip, tmp_path):
    from kfstudio.analysis import own_keyframes

    library = read_library(clip / "lib.kfl")
    own = own_keyframes(library, clip / "video.mp4")
    assert sorted(own) == sorted({k.frame for k in library.keyframes})
    other = tmp_path / "other"
    assert main(["synth", "--out", str(other), "--seconds", "4", "--seed", "6",
                 "--size", "400x300"]) == 0
    assert own_keyframes(library, other / "video.mp4") == {}


def test_track_stages_are_cached_and_keyed_by_what_changes_them(clip, analysed, tmp_path):
    """A run with nothing changed recomputes nothing and equals a fresh one; each input
    alone (parameters, level, fusion options, an edited key frame) recomputes its part."""
    from dataclasses import replace

    from kfstudio.model import Library
    from kfstudio.track.config import LocaliseConfig
    from kfstudio.track.temporal import FusionConfig

    library, result = analysed
    cached = replace(result, cache_dir=str(tmp_path / "c"))

    reports = []

    def run(analysis, lib=library, **kw):
        totals = {}
        reports.clear()

        def note(stage, done, total):
            totals[stage] = total
            reports.append((stage, done, total))

        t = track(analysis, lib, workers=2, progress=note, **kw)
        return t, totals

    first, totals = run(cached)
    matched = totals["chain"]
    assert matched > 100 and totals["fuse"] == len(first.joints)
    # the fusion's bar (two passes over the frames) rises once to its end
    fuse = [d for s, d, _ in reports if s == "fuse"]
    assert fuse == sorted(fuse) and fuse[-1] == len(first.joints)
    again, totals = run(cached)
    assert totals == {"chain": 0, "fuse": 0}
    np.testing.assert_array_equal(again.joints, first.joints)
    fresh, _ = run(replace(result, cache_dir=None))
    np.testing.assert_array_equal(fresh.joints, first.joints)
    _, totals = run(cached, fusion=FusionConfig(obs_sd=0.2))
    assert totals == {"chain": 0, "fuse": len(first.joints)}
    _, totals = run(cached, config=LocaliseConfig(seed=3))
    assert totals["chain"] == matched
    _, totals = run(cached, level="chain")
    assert totals["chain"] == matched
    k = library.keyframes[2]  # an upper key frame: only frames that chose it change
    joints = k.joints.copy()
    joints[:, 0] += 2.0
    edited = Library(library.skeleton, (*library.keyframes[:2], replace(k, joints=joints),
                                        *library.keyframes[3:]))
    moved = analyse(clip / "video.mp4", edited, PipelineOptions(), cache_dir=clip / "cache")
    after, totals = run(replace(moved, cache_dir=str(tmp_path / "c")), lib=edited)
    chose = int(((first.chosen == 2) | (after.chosen == 2)).any(axis=1).sum())
    assert 0 < totals["chain"] <= chose < matched


def test_a_player_in_other_colours_is_matched_unpruned_and_cached(clip, tmp_path):
    # the clip with its colour channels swapped: the head/body filters' reference (the
    # library's first key frame, in the clip's own colours) fits nothing there, so no
    # quadrangle is reported, V is not pruned, and a re-run recomputes nothing
    from kfstudio.io.video import open_video, write_video

    library = read_library(clip / "lib.kfl")
    with open_video(clip / "video.mp4") as video:
        frames = [video[t][..., ::-1].copy() for t in range(60)]
        fps, size = video.fps, video.size
    other = tmp_path / "other.mp4"
    write_video(other, frames, fps, size)
    cache = tmp_path / "cache"
    pruned = analyse(other, library, PipelineOptions(), cache_dir=cache)
    assert pruned.quads is not None and np.isnan(pruned.quads).all()
    plain = analyse(other, library, PipelineOptions(prune=False))
    np.testing.assert_array_equal(pruned.results.distances, plain.results.distances)
    stages = {}
    again = analyse(other, library, PipelineOptions(), cache_dir=cache,
                    progress=lambda stage, done, total: stages.__setitem__(stage, total))
    assert again.recomputed == () and stages.get("match", 0) == 0
    np.testing.assert_array_equal(again.results.distances, pruned.results.distances)
    # the track says so: no region in any frame (JSON null)
    meta = track(pruned, library, level="prune", fuse=False).meta
    assert len(meta["quads"]) == 60 and all(f == [None, None] for f in meta["quads"])


def test_the_studio_summary_says_where_no_head_body_region_was_found():
    from types import SimpleNamespace

    from kfstudio.studio.matcher_job import run_summary

    quads = np.zeros((5, 2, 4, 2))
    quads[1:3, 1] = np.nan
    analysis = SimpleNamespace(recomputed=(), retransferred=(), quads=quads,
                               empty_frames=lambda: np.zeros(0, np.int64),
                               regions=SimpleNamespace(fitted=None))
    library = SimpleNamespace(keyframes=(1, 2))
    assert "head/body regions not found on 2 frames" in run_summary(analysis, library, {}, 0)
    analysis.quads = np.zeros((5, 2, 4, 2))
    assert "head/body" not in run_summary(analysis, library, {}, 0)
    assert "scaled" not in run_summary(analysis, library, {}, 0)
    analysis.regions.fitted = (1.21, -0.075, 0.0)  # track.region_fit moved the regions
    assert "regions scaled x1.21" in run_summary(analysis, library, {}, 0)


def test_cached_quadrangles_follow_the_library_reference(clip, analysed, tmp_path):
    """Head and body quadrangles are tracked from the library's reference key frame: a
    library with another reference on the same regions and cache (a merged library, then one
    of its parts) gets its own, as a fresh run does."""
    from kfstudio.model import Library
    from kfstudio.track.bodytrack import reference_keyframe

    library, first = analysed
    other = Library(library.skeleton, tuple(reversed(library.keyframes)))
    assert (reference_keyframe(other.keyframes, other.skeleton)[0].name
            != reference_keyframe(library.keyframes, library.skeleton)[0].name)
    cache = tmp_path / "cache"
    a = analyse(clip / "video.mp4", library, PipelineOptions(), boxes=first.boxes,
                cache_dir=cache)
    b = analyse(clip / "video.mp4", other, PipelineOptions(), boxes=first.boxes,
                cache_dir=cache)
    fresh = analyse(clip / "video.mp4", other, PipelineOptions(), boxes=first.boxes)
    np.testing.assert_array_equal(b.quads, fresh.quads)
    assert not np.array_equal(a.quads, b.quads, equal_nan=True)


def test_detect_by_motion_finds_the_forehands_in_the_tracked_joints(clip, analysed, tmp_path,
                                                                     capsys):
    """The stroke read off the track (detection.detect_by_motion): each movement from the
    start key frame's pose towards the backswing's, at its onset, is a forehand's start
    (the backhand's swing passes that way too: one false start, as measured). The CLI's
    --by motion writes the same."""
    from kfstudio.detection import detect_by_motion

    library, result = analysed
    truth = read_truth(clip / "truth.json")
    t = track(result, library)
    out = detect_by_motion(result, library, t, "forehand_start")
    assert out["by"] == "motion" and out["next"] == "forehand_backswing"
    assert len(out["progress"]) == truth.n_frames
    assert out["curves"] == detect(result, library)["curves"]
    found = [d["frame"] for d in out["detections"]]
    score = score_detections(found, truth.event_frames("forehand_start"))
    assert score["recall"] == 1.0 and score["precision"] >= 0.5, (found, score)
    peaks = detect_by_motion(result, library, t, "forehand_start", at="peak")["detections"]
    assert [d["onset"] for d in peaks] == found
    assert all(p["frame"] >= d["frame"] for p, d in zip(peaks, out["detections"], strict=True))
    with pytest.raises(ValueError, match="stroke of one key frame"):
        detect_by_motion(result, library, t, "forehand_follow")
    args = ["--library", str(clip / "lib.kfl"), "--cache", str(clip / "cache")]
    det = tmp_path / "m.json"
    assert main(["detect", str(clip / "video.mp4"), *args, "--by", "motion",
                 "--out", str(det)]) == 0
    assert "by the motion towards forehand_backswing (at its onset)" in capsys.readouterr().out
    written = json.loads(det.read_text())
    assert [e["frame"] for e in written["events"]] == found
    assert main(["detect", str(clip / "video.mp4"), *args, "--at", "peak",
                 "--out", str(det)]) == 2
    assert "give --by motion with it" in capsys.readouterr().err
    assert main(["detect", str(clip / "video.mp4"), *args, "--by", "motion", "--single",
                 "--out", str(det)]) == 2
    assert "--single set the distance curves' rule" in capsys.readouterr().err
    assert main(["detect", str(clip / "video.mp4"), *args, "--anyway",
                 "--out", str(det)]) == 2
    assert "give --by motion with it" in capsys.readouterr().err


def test_detect_by_motion_reports_nothing_where_the_library_does_not_fit(analysed):
    """Where the track says the library does not fit the video, its skeleton is a guess:
    every movement is left out with the reason, and ``anyway`` reports them as a fitting
    track would."""
    from dataclasses import replace

    from kfstudio.detection import UNFIT, detect_by_motion

    library, result = analysed
    t = track(result, library)
    assert t.meta["fit"]["verdict"] == "fits"
    fitting = detect_by_motion(result, library, t, "forehand_start")
    assert fitting["fits"] and fitting["detections"]
    meta = {**t.meta, "fit": {**t.meta["fit"], "verdict": "does not fit"}}
    unfit = replace(t, meta=meta)
    out = detect_by_motion(result, library, unfit, "forehand_start")
    assert not out["fits"] and out["detections"] == []
    assert [d["frame"] for d in out["rejected"] if d.get("reason") == UNFIT] == [
        d["frame"] for d in fitting["detections"]]
    assert len(out["rejected"]) == len(fitting["detections"]) + len(fitting["rejected"])
    forced = detect_by_motion(result, library, unfit, "forehand_start", anyway=True)
    assert forced["detections"] == fitting["detections"]
    assert forced["rejected"] == fitting["rejected"]


def test_the_person_finders_share_is_kept_with_the_cached_regions(clip, analysed, tmp_path):
    """Another video (the clip under another name: none of the library's key frames is its
    own) has its region found by the person finder alone; the frames it searched come back
    from the cache as found, and so does the share the fit reads (``Regions.found_share``).
    With its own key frames anchoring the region the share is not asked for."""
    import shutil

    from kfstudio.analysis import _regions
    from kfstudio.io import open_video
    from kfstudio.io.cache import ResultCache

    library, own = analysed
    assert own.regions.found_share() is None and own.fit(library).found is None
    other = tmp_path / "other.mp4"
    shutil.copy(clip / "video.mp4", other)
    cache = ResultCache(tmp_path / "cache", other)
    with open_video(other) as video:
        fresh = _regions(video, library, cache, None, {}, None, None)
        cached = _regions(video, library, cache, None, {}, None, None)
    assert np.flatnonzero(fresh.searched).tolist() == list(range(0, len(fresh.boxes), 5))
    share = fresh.found_share()
    assert share is not None and 0 < share <= 1
    np.testing.assert_array_equal(cached.searched, fresh.searched)
    np.testing.assert_array_equal(cached.boxes, fresh.boxes)
    assert cached.found_share() == share
