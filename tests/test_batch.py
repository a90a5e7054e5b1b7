import pytest

from kfstudio.batch import run_batch
from kfstudio.cli import main
from kfstudio.io import read_truth
from kfstudio.io.track import read_track
from kfstudio.track.pipeline import PipelineOptions


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch")
    videos = root / "videos"
    for seed in (1, 2):
        clip = root / f"clip{seed}"
        assert main(["synth", "--out", str(clip), "--seconds", "3", "--seed", str(seed),
                     "--strokes", "F", "--size", "240x180"]) == 0
        videos.mkdir(exist_ok=True)
        (clip / "video.mp4").rename(videos / f"clip{seed}.mp4")
    truth = read_truth(root / "clip1" / "truth.json")
    start = truth.events[0][0]
    specs = ["--keyframe", f"a:{start}:upper", "--keyframe", f"b:{start + 12}:upper",
             "--keyframe", f"c:{start}:lower"]
    assert main(["library", "make", str(videos / "clip1.mp4"), "--truth",
                 str(root / "clip1" / "truth.json"), *specs, "--out", str(root / "lib.kfl")]) == 0
    return root


def test_batch_tracks_every_video_and_skips_finished_ones(folder, capsys):
    out = folder / "out"
    args = ["batch", str(folder / "videos"), "--library", str(folder / "lib.kfl"),
            "--out", str(out), "--workers", "1"]
    assert main(args) == 0
    # only the tracks: the cache lives in the per-user folder, not in --out or the videos'
    assert sorted(p.name for p in out.iterdir()) == ["clip1.kft", "clip2.kft"]
    assert sorted(p.name for p in (folder / "videos").iterdir()) == ["clip1.mp4", "clip2.mp4"]
    assert read_track(out / "clip2.kft").n_frames == 75
    capsys.readouterr()
    assert main(args) == 0
    said = capsys.readouterr().out
    assert "0 videos done" in said and "skipped 2 videos already tracked" in said


def test_batch_on_a_local_dask_cluster(folder):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        done = run_batch(folder / "videos", folder / "lib.kfl", folder / "dask_out",
                         PipelineOptions(), scheduler=cluster.scheduler_address)
    assert len(done) == 2
    assert read_track(folder / "dask_out" / "clip1.kft").n_frames == 75


def test_stage_bars_follow_one_another_without_cursor_movements(capsys):
    """The CLI's progress (``cli_pipeline._stages``): stages run one after another, so a new
    stage's bar closes the earlier one, each ends complete, and a log that is not a terminal
    gets no cursor movements (tqdm moves up a line to redraw a bar below another)."""
    from kfstudio.cli_pipeline import _stages

    update, close = _stages("clip.mp4")
    for stage in ("region", "match", "chain"):
        for done in range(1, 6):
            update(stage, done, 5)
    close()
    err = capsys.readouterr().err
    assert "\x1b[A" not in err
    for stage in ("region", "match", "chain"):
        assert f"{stage} clip.mp4: 100%" in err
