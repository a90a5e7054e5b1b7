"""Make sample_data/pose2sim_cam01 from the Pose2Sim demo in the shared data folder.

    .venv/bin/python sample_data/make_pose2sim.py

cam01 (1080x1920, 60 fps, 100 frames) is scaled by 1/4 to 270x480; its OpenPose BODY_25B
keypoints are converted to the truth schema and marked as an estimator's output.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from kfstudio.io import open_video, write_truth, write_video
from kfstudio.io.shared import pose2sim_video, read_pose2sim_keypoints, shared_data_dir

SCALE = 0.25
OUT = Path(__file__).parent / "pose2sim_cam01"


def main() -> None:
    OUT.mkdir(exist_ok=True)
    with open_video(pose2sim_video(1), max_side=round(1920 * SCALE)) as video:
        size, fps = video.size, video.fps
        write_video(OUT / "video.mp4", iter(video), fps, size)
    truth = read_pose2sim_keypoints(1, fps, size, scale=size[1] / 1920)
    write_truth(OUT / "truth.json", truth)
    shutil.copy(shared_data_dir() / "pose2sim" / "LICENSE_BSD-3-Clause", OUT)
    print(f"wrote {truth.n_frames} frames of {size[0]}x{size[1]} to {OUT}")


if __name__ == "__main__":
    main()
