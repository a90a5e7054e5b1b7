"""The video with the skeleton drawn: every frame written, joints in their colours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kfstudio.io import open_video, write_video
from kfstudio.model import PROVENANCE, Skeleton, Track

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"


def _clip(tmp_path, n=12):
    video = tmp_path / "clip.mp4"
    grey = np.full((240, 320, 3), 90, np.uint8)
    write_video(video, iter([grey] * n), 15.0, (320, 240))
    sk = Skeleton.person()
    joints = np.zeros((n, 14, 4), np.float32)
    joints[:, :, 0] = np.linspace(40, 280, 14)
    joints[:, :, 1] = 120
    joints[:, :, 2] = 1
    joints[:, :, 3] = 1
    joints[:, 5, 1:3] = (200, 0)  # not seen (off the line of the others): not drawn
    prov = np.full((n, 14), PROVENANCE.index("keyframe"), np.uint8)
    prov[:, 3] = PROVENANCE.index("user")
    return video, Track(sk, 15.0, str(video), (), (), np.zeros((n, 0), np.int32),
                        np.zeros((n, 0), np.float32), joints, prov,
                        {"boxes": [[10.0, 10.0, 300.0, 230.0]] * n})


def test_render_writes_every_frame_with_the_joints_in_their_colours(tmp_path, capsys):
    from kfstudio.cli import main
    from kfstudio.io.track import write_track
    from kfstudio.studio.overlays import PROVENANCE_COLOURS

    video, track = _clip(tmp_path)
    write_track(tmp_path / "t.kft", track)
    out = tmp_path / "overlay.mp4"
    assert main(["render", str(video), "--track", str(tmp_path / "t.kft"), "--out",
                 str(out)]) == 0
    with open_video(out) as v:
        assert len(v) == 12 and v.size == (320, 240) and v.fps == pytest.approx(15.0)
        frame = v[7].astype(int)
    def colour_at(j):
        x, y = int(track.joints[7, j, 0]), int(track.joints[7, j, 1])
        return frame[y, x][::-1]  # BGR -> RGB
    assert np.abs(colour_at(0) - PROVENANCE_COLOURS["keyframe"]).max() < 40
    assert np.abs(colour_at(3) - PROVENANCE_COLOURS["user"]).max() < 40
    assert np.abs(colour_at(5) - 90).max() < 40  # an unseen joint is not drawn
    assert "rendered 12 frames" in capsys.readouterr().out


def test_render_refuses_a_track_of_another_video(tmp_path, capsys):
    from kfstudio.cli import main
    from kfstudio.io.track import write_track

    _, track = _clip(tmp_path, n=12)
    write_track(tmp_path / "t.kft", track)
    assert main(["render", str(SAMPLE / "video.mp4"), "--track", str(tmp_path / "t.kft"),
                 "--out", str(tmp_path / "o.mp4")]) == 2
    assert "not the track of this video" in capsys.readouterr().err


def test_the_studio_downloads_the_video_with_the_skeleton(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.io.track import write_track
    from kfstudio.studio.serve import start

    video, track = _clip(tmp_path)
    write_track(tmp_path / "t.kft", track)
    server, st = start([str(video)], project=tmp_path / "p", port=0,
                       track=str(tmp_path / "t.kft"))
    try:
        st.session.edit("correct_joint", frame=2, joint=0, x=60.0, y=60.0)
        (tmp_path / "o.mp4").write_bytes(st.overlay_bytes())
    finally:
        st.close()
        server.stop()
    with open_video(tmp_path / "o.mp4") as v:
        assert len(v) == 12
        from kfstudio.studio.overlays import PROVENANCE_COLOURS

        assert np.abs(v[2].astype(int)[60, 60][::-1] - PROVENANCE_COLOURS["user"]).max() < 40
