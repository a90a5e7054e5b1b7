"""The annotation-effort benchmark's quick mode runs end to end (the issue asks that it
finish within 5 minutes for the tests)."""

from __future__ import annotations

import re
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_annotation_effort_quick(tmp_path):
    t = time.monotonic()
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "annotation_effort.py"),
                          "--quick", "--out", str(tmp_path)], capture_output=True, text=True,
                         cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    seqs = [line for line in lines if line.startswith(("sample", "render"))]
    assert len(seqs) == 2 and all("kfstudio" in s and "anchored LK" in s for s in seqs)
    assert all("after the shared start" in s for s in seqs)
    for name in ("post-start clicks ratio kfstudio/interpolation",
                 "post-start clicks ratio kfstudio/anchored"):
        ratio = re.search(name + r" = ([0-9.]+)", out.stdout)
        assert ratio and 0 <= float(ratio.group(1)) < 5, out.stdout
    whole = re.search(r"all clicks ratio kfstudio/interpolation = ([0-9.]+), "
                      r"kfstudio/anchored = ([0-9.]+)", out.stdout)
    assert whole and 0 < float(whole.group(1)) < 5 and 0 < float(whole.group(2)) < 5
    assert re.search(r"no more clicks than the best baseline on [0-2] of 2", out.stdout)
    assert (tmp_path / "annotation_effort.png").stat().st_size > 10_000
    assert time.monotonic() - t < 300


@pytest.mark.slow
def test_annotation_effort_quick_with_corrections_only(tmp_path):
    """The annotator who corrects and never promotes: one run, then the corrections fused
    near them (track.corrections); the clicks only fall as PCK rises."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "annotation_effort.py"),
                          "--quick", "--corrections", "--only", "sample"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    line = next(s for s in out.stdout.splitlines() if s.startswith("sample"))
    got = re.search(r"kfstudio (\d+) clicks.*? PCK ([0-9.]+);", line)
    assert got and int(got.group(1)) >= 28 and 0.5 < float(got.group(2)) <= 1.0, line
    assert re.search(r"post-start clicks ratio kfstudio/interpolation = [0-9.]+", out.stdout)


def test_annotation_effort_refuses_an_unknown_setting(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "annotation_effort.py"),
                          "--quick", "--only", "sample", "--settings", "stride=5"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert out.returncode != 0
    assert "unknown setting 'stride'" in out.stderr


def test_annotation_effort_runs_kfstudio_with_the_changed_settings(monkeypatch):
    """``--settings`` reaches kfstudio's analysis and track (the baselines have none)."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import annotation_effort as effort
    from speed_curve import parse_setting

    from kfstudio.io import open_video, read_truth

    sample = ROOT / "sample_data" / "forehand"
    truth = read_truth(sample / "truth.json")
    seen = {}

    def analyse(video, library, options=None, **kwargs):
        seen["analyse"] = (options, kwargs)
        return types.SimpleNamespace(boxes="regions")

    def track(analysis, library, **kwargs):
        seen["track"] = kwargs
        return "track"

    monkeypatch.setattr(effort, "analyse", analyse)
    monkeypatch.setattr(effort, "track", track)
    made = parse_setting("detect_stride=1,body_particles=50,options.rho=0.5")[1]
    with open_video(sample / "video.mp4") as v:
        run = effort.runner(sample / "video.mp4", v, "full", 1, None, None, made)
        assert run(effort.start_keys(truth)) == ("track", "regions")
    options, kwargs = seen["analyse"]
    assert options.rho == 0.5 and kwargs["region"].detect_stride == 1
    assert kwargs["config"].body_particles == 50
    assert seen["track"]["config"].body_particles == 50


def test_a_setting_two_configurations_share_must_say_which(monkeypatch):
    """``rho`` is the chain filter's outlier share and the matcher's subset sampling: the
    plain name is refused (it once set the first silently), the qualified one reaches its
    own configuration only."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    from speed_curve import parse_setting

    from kfstudio.track.config import LocaliseConfig
    from kfstudio.track.pipeline import PipelineOptions

    with pytest.raises(SystemExit, match=r"ambiguous setting 'rho'.*config\.rho or options\.rho"):
        parse_setting("rho=0.125")
    made = parse_setting("options.rho=0.125")[1]
    assert made["options"].rho == 0.125 and made["config"].rho == LocaliseConfig().rho
    made = parse_setting("config.rho=0.1,detect_stride=5")[1]
    assert made["config"].rho == 0.1 and made["options"].rho == PipelineOptions().rho
    assert made["region"].detect_stride == 5
    for bad in ("region.rho=1", "chain.rho=1", "nothing=1"):
        with pytest.raises(SystemExit, match="unknown setting"):
            parse_setting(bad)


def test_another_annotator_drags_at_another_tolerance(monkeypatch, tmp_path):
    """``--drag``: the annotator drags the joints further off than that x the box, so a
    looser one drags fewer; a value outside (0, 1) is refused."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import annotation_effort as effort
    import numpy as np

    truth = np.array([[10.0, 10.0, 2], [50.0, 50.0, 2], [90.0, 90.0, 0]])
    pred = truth.copy()
    pred[0, 0] += 4.5  # 0.045 x a box of 100
    pred[1, 0] += 6.0  # 0.06 x
    monkeypatch.setattr(effort, "DRAG", effort.DRAG)  # restored after the test
    clicks = {}
    for drag in (0.04, 0.05, 0.07):
        effort._annotator(drag)
        fixed, clicks[drag] = effort.correct(pred, truth, 100.0)
        assert np.allclose(fixed[:2, :2], truth[:2, :2]) == (clicks[drag] == 2)
    assert clicks == {0.04: 2, 0.05: 1, 0.07: 0}
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "annotation_effort.py"),
                          "--quick", "--drag", "1.5"], capture_output=True, text=True,
                         cwd=tmp_path, timeout=120)
    assert out.returncode == 2 and "--drag needs a fraction" in out.stderr
