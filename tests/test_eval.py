"""The accuracy report: its baselines, its ground truth from masks, and `kfstudio eval --quick`
end to end (complete and well-formed; the figures themselves are the report's business)."""

import json
import math

import cv2
import numpy as np
import pytest

from kfstudio.cli import main
from kfstudio.evaluation.recognition import ORACLE, SEVERAL, pose_distances, pose_oracle, scored
from kfstudio.evaluation.tracking import GIVEN, METHOD_HELP
from kfstudio.evaluation.weizmann import cycle_starts, keyframe_pair, pool
from kfstudio.model import EdgeSet, Keyframe, Library, Skeleton
from kfstudio.track.baselines import keyframe_copy, lucas_kanade

from .conftest import shared_data_dir


def _textured(rng, h=120, w=160):
    img = cv2.GaussianBlur(rng.integers(0, 255, (h, w)).astype(np.uint8), (0, 0), 2.0)
    return cv2.cvtColor(cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX), cv2.COLOR_GRAY2BGR)


def test_lucas_kanade_follows_a_translating_texture():
    rng = np.random.default_rng(0)
    big = _textured(rng, 200, 260)
    shifts = [(0, 0), (2, 1), (4, 3), (7, 4), (9, 6)]
    frames = [big[40 - dy : 160 - dy, 50 - dx : 210 - dx] for dx, dy in shifts]
    start = np.array([[40.0, 50.0, 2], [100.0, 60.0, 2], [80.0, 90.0, 0]])
    out = lucas_kanade(frames, start)
    assert out.shape == (5, 3, 4)
    for t, (dx, dy) in enumerate(shifts):
        np.testing.assert_allclose(out[t, :, :2], start[:, :2] + [dx, dy], atol=0.3)
    np.testing.assert_array_equal(out[:, :, 2], [[1, 1, 0]] * 5)  # visibility from start
    with pytest.raises(ValueError, match="shape"):
        lucas_kanade(frames, np.zeros(3))


def test_lucas_kanade_keeps_a_lost_point_where_it_was():
    rng = np.random.default_rng(1)
    a = _textured(rng)
    out = lucas_kanade([a, np.zeros_like(a)], np.array([[80.0, 60.0]]))
    assert out[1, 0, 3] in (0.0, 1.0)
    if out[1, 0, 3] == 0.0:
        np.testing.assert_array_equal(out[1, 0, :2], [80.0, 60.0])


def test_keyframe_copy_maps_the_key_frames_box_onto_the_frames():
    sk = Skeleton.person()
    joints = np.zeros((14, 3))
    joints[:, 0], joints[:, 1], joints[:, 2] = np.arange(14) + 100, np.arange(14) + 50, 1
    k = Keyframe("k", "upper", "a.mp4", 0, (90.0, 40.0, 130.0, 80.0), EdgeSet.empty(), joints,
                 tuple(np.zeros(0, np.int64) for _ in range(14)))
    lib = Library(sk, (k,))
    boxes = np.array([[90.0, 40.0, 130.0, 80.0], [190.0, 40.0, 270.0, 120.0]])
    out = keyframe_copy(np.array([[0], [0]]), ("upper",), lib, boxes)
    up = list(sk.upper)
    np.testing.assert_allclose(out[0, up, :2], joints[up, :2])
    # centre (110, 60) -> (230, 80), scale 2
    np.testing.assert_allclose(out[1, up, :2], (joints[up, :2] - [110, 60]) * 2 + [230, 80])
    assert np.all(out[:, list(sk.lower)] == 0)  # the lower half was not asked for


def _stroke_library():
    """One upper-body stroke of four key frames (frames 10, 14, 18, 22) of a figure whose
    right wrist sweeps around."""
    sk = Skeleton.person()
    base = np.column_stack([np.arange(14) * 3.0 + 100, np.arange(14) * 5.0 + 40, np.ones(14)])
    keys = []
    for i, frame in enumerate((10, 14, 18, 22)):
        j = base.copy()
        j[sk.index("r_wrist"), :2] += 40 * np.array([np.cos(i), np.sin(i)])
        keys.append(Keyframe(f"k{i}", "upper", "a.mp4", frame, (90.0, 30.0, 160.0, 120.0),
                             EdgeSet.empty(), j, tuple(np.zeros(0, np.int64) for _ in range(14))))
    return Library(sk, tuple(keys))


def test_pose_distance_ignores_place_and_size_and_the_oracle_finds_the_stroke():
    lib = _stroke_library()
    k = lib.keyframes[2]
    moved = k.joints.copy()
    moved[:, :2] = moved[:, :2] * 1.7 + [55.0, -20.0]
    d = pose_distances(moved[None], lib, [0, 1, 2, 3])[0]
    assert d[2] < 1e-9 and d[[0, 1, 3]].min() > 0.05
    # a video of the ready pose (key frame 0's) with the stroke played twice, from frame 40
    # and at 1.5x size from frame 120: both starts found (within the rule's slack of a frame;
    # the ready pose is the first key frame's), nothing else
    joints = np.repeat(lib.keyframes[0].joints[None], 200, 0)
    for start, scale in ((40, 1.0), (120, 1.5)):
        for i, kf in enumerate(lib.keyframes):
            for t in range(4):
                joints[start + 4 * i + t, :, :2] = kf.joints[:, :2] * scale
    found = pose_oracle(joints, lib)
    assert len(found) == 2 and np.abs(np.array(found) - [40, 120]).max() <= 1


def _jack_masks(n=60, period=20):
    """A stick figure whose legs and arms open and close: legs together at t = 0, 20, 40."""
    masks = np.zeros((n, 100, 80), bool)
    for t in range(n):
        s = 0.5 - 0.5 * math.cos(2 * math.pi * t / period)  # 0 closed, 1 open
        m = masks[t]
        m[20:60, 36:44] = True  # torso
        spread = int(round(2 + 18 * s))
        m[60:95, 40 - spread - 2 : 40 - spread + 2] = True
        m[60:95, 40 + spread - 2 : 40 + spread + 2] = True
        arm = int(round(4 + 26 * s))
        m[25:29, 40 - arm : 40 + arm] = True
    return masks


def test_cycle_starts_from_masks():
    masks = _jack_masks()
    starts = cycle_starts(masks, "jack")
    np.testing.assert_array_equal(starts, [20, 40])  # 0 and 59 are too near the ends
    assert keyframe_pair(starts) == (20, 30)
    walk = cycle_starts(masks, "walk")  # leg spread maxima: the open pose
    np.testing.assert_array_equal(walk, [10, 30, 50])
    # a step a frame into the clip, or a frame before its end, is a step (seen on one side)
    np.testing.assert_array_equal(cycle_starts(masks[9:], "walk"), [1, 21, 41])
    np.testing.assert_array_equal(cycle_starts(masks[:52], "walk"), [10, 30, 50])
    with pytest.raises(ValueError, match="jack"):
        cycle_starts(masks, "run")
    with pytest.raises(ValueError, match="two cycle starts"):
        keyframe_pair(np.array([5]))


def test_scoring_drops_the_key_frames_own_event():
    s = scored([10, 31, 52, 70], [10, 30, 50], excluded=[10])
    assert (s["hits"], s["found"], s["truth"]) == (2, 3, 2)
    assert s["precision"] == pytest.approx(2 / 3) and s["recall"] == 1.0
    total = pool([s, scored([5], [5, 40], [])])
    assert (total["hits"], total["found"], total["truth"]) == (3, 4, 4)


def test_analyse_refuses_boxes_of_the_wrong_shape(tmp_path):
    from kfstudio.analysis import analyse
    from kfstudio.evaluation.cases import SAMPLE
    from kfstudio.io.library import read_library

    lib = read_library(SAMPLE / "library.kfl")
    with pytest.raises(ValueError, match="boxes must be finite"):
        analyse(SAMPLE / "video.mp4", lib, boxes=np.zeros((3, 4)))


@pytest.mark.slow
def test_quick_report_is_complete_and_well_formed(tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["eval", "--quick", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["format"] == "kfstudio-eval" and res["format_version"] == 1
    assert res["run"]["mode"] == "quick" and res["run"]["seconds"] > 0
    shared = shared_data_dir() is not None
    cases = set(res["tracking"])
    assert {"sample", "pose2sim cam01", "pose2sim cam01 panned"} <= cases
    assert any(c.startswith("penn ") for c in cases) == shared
    assert any(c.startswith("penn golf ") for c in cases) == shared
    if not shared:
        assert {"Penn Action strokes", "Penn Action golf swings"} <= set(res["skipped"])
    own_only = {"anchored Lucas-Kanade", "linear interpolation"}  # need own key frames
    base = set(METHOD_HELP) - {GIVEN} - own_only
    for name, fig in res["tracking"].items():
        methods = fig["methods"]
        assert base <= set(methods), name
        assert (GIVEN in methods) == name.startswith("penn ")
        assert (own_only <= set(methods)) == (not name.startswith("penn ")), name
        region = fig["region"]
        assert 0.0 <= region["iou_mean"] <= 1.0 and 0.0 <= region["iou_share_07"] <= 1.0
        assert sum(region["sources"].values()) == fig["n_frames"]
        assert region["empty_frames"] >= 0
        assert fig["confidence"]["spearman"] is None or -1 <= fig["confidence"]["spearman"] <= 1
        assert isinstance(fig["tuned_on"], bool)
        assert 0 < fig["frames"] <= fig["n_frames"]
        for m, row in methods.items():
            for key in ("pck10_upper", "pck20_upper", "pck10_lower", "pck20_lower"):
                assert 0.0 <= row[key] <= 1.0, (name, m, key)
            assert row["pck10_upper"] <= row["pck20_upper"]
            assert row["mean_error_upper"] >= 0 and row["ms_per_frame"] > 0
            assert len(row["error_per_joint"]) == 14
            assert len(row["error_over_time"]) == fig["frames"]
    if shared:
        for setting in res["regions"]["weizmann"]["eli_jack"].values():
            assert 0.0 <= setting["iou_mean"] <= 1.0
    tennis = res["recognition"]["tennis"]
    assert "sample" in tennis and any(c.startswith("render") for c in tennis)
    assert {"penn strokes", "penn strokes panned"} <= set(tennis) if shared else True
    if not shared:
        assert "Penn Action stroke recognition" in res["skipped"]
    golf = res["recognition"].get("golf", {})
    assert set(golf) == ({"penn golf 810"} if shared else set())
    for fig in golf.values():
        assert set(fig["methods"]) == {"swing_top curves", "swing_top by motion, onset",
                                       "swing_impact by motion, end"}
        for row in fig["methods"].values():
            assert row["truth"] == 1 and 0 <= row["f1"] <= 1
    contact = {c for c in tennis if c.endswith(", contact")}
    assert contact == ({"penn strokes, contact", "penn strokes panned, contact"} if shared
                       else set())
    for name, fig in tennis.items():
        for row in fig["methods"].values():
            assert 0 <= row["f1"] <= 1 and row["hits"] <= min(row["found"], row["truth"])
        if name in contact:  # the stroke's contact: order structure only, and the oracle
            assert fig["label"] == "forehand_contact" and fig["events"]
            assert {"order aligned", "order single", ORACLE} == set(fig["methods"])
            continue
        assert {"order aligned", "order single", "shape-context aligned",
                "chamfer aligned", SEVERAL, ORACLE} == set(fig["methods"])
        for stroke, row in fig["methods"][SEVERAL]["other_strokes"].items():
            assert stroke in ("backhand", "serve") and row["truth"] > 0
    assert "with backhand + serve libraries" in (out / "report.md").read_text()
    for part in ("weizmann_frames", "weizmann_silhouettes"):
        got = res["recognition"][part]
        assert ("skipped" in got) == (not shared)
        if shared:
            rows = ([r for f in got.values() for r in f["methods"].values()]
                    if part == "weizmann_frames"
                    else [r for f in got.values() for r in f["pooled"].values()])
            assert rows and all(0 <= r["f1"] <= 1 for r in rows)
            methods = (next(iter(got.values()))["methods"] if part == "weizmann_frames"
                       else next(iter(got.values()))["pooled"])
            assert {"order", "order residual", "shape-context", "chamfer"} == set(methods)
    md = (out / "report.md").read_text()
    for name in res["tracking"]:
        assert f"### {name}" in md
    for png in ("tracking_pck.png", "tracking_joints.png", "drift.png", "recognition.png"):
        assert f"]({png})" in md
        img = cv2.imread(str(out / png))
        assert img is not None and img.shape[0] > 200 and img.shape[1] > 400
    assert "wrote" in capsys.readouterr().out
