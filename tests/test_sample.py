"""The shipped sample end to end: the figures the pipeline promises (about a minute)."""

from pathlib import Path

import pytest

from kfstudio.analysis import analyse, track
from kfstudio.detection import detect
from kfstudio.io import read_truth
from kfstudio.io.library import read_library
from kfstudio.track.metrics import pck
from kfstudio.track.pipeline import PipelineOptions
from kfstudio.track.recognise import score_detections

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


@pytest.mark.slow
def test_sample_detection_and_tracking(tmp_path):
    library = read_library(SAMPLE / "library.kfl")
    truth = read_truth(SAMPLE / "truth.json")
    result = analyse(SAMPLE / "video.mp4", library, PipelineOptions(), workers=2,
                     cache_dir=tmp_path)
    found = [d["frame"] for d in detect(result, library)["detections"]]
    s = score_detections(found, truth.event_frames("forehand_start"))
    assert s["f1"] >= 0.85, s
    t = track(result, library)
    assert pck(t.joints, truth.joints, truth.boxes, 0.2, library.skeleton.upper) >= 0.85
    assert pck(t.joints, truth.joints, truth.boxes, 0.2, library.skeleton.lower) >= 0.9
