"""Reference joints for the golf swings that have none, made by the estimator that made the
others': MediaPipe Pose (the "full" landmark model, tracking between frames, smoothed).

../shared/data/golf_swings gives MediaPipe's 33 landmarks for swings 1-3 and none for
``swing6.mp4`` and ``unlabelled_golf_swing.mp4``. This writes them for those two in the
same CSV layout (``frame``, ``x_i, y_i, z_i, v_i``, ``phase`` left empty), so that the
libraries of golfers 1-3 can be scored on two more golfers nothing was tuned on
(``benchmarks/cross_person.py --held-out --reference DIR``). It first runs the estimator
on swings 1-3 and prints how far its landmarks are from the shipped ones (the same
estimator and settings should be within a pixel or two), so that the new references are
of the same kind as the old.

MediaPipe is no dependency of kfstudio (its wheels pin their own numpy and OpenCV): run
this in an environment of its own, which needs nothing of kfstudio's:

    python3 -m venv /tmp/mp && /tmp/mp/bin/pip install mediapipe==0.10.14
    /tmp/mp/bin/python benchmarks/golf_reference.py --out /tmp/golf_reference

About 30 s on 2 cores. Writes only into --out.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from pathlib import Path

import numpy as np

UNLABELLED = ("swing6.mp4", "unlabelled_golf_swing.mp4")
LABELLED = ("swing1", "swing2", "swing3")
# the landmarks the person skeleton uses (kfstudio.io.shared.MEDIAPIPE_MAP and the
# shoulders for the neck)
USED = (0, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28)


def landmarks(video: Path) -> list[dict]:
    """One row per frame: MediaPipe Pose's 33 landmarks (zeros where it finds nobody)."""
    import cv2
    import mediapipe as mp

    rows = []
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise SystemExit(f"error: {video} cannot be read as a video")
    with mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1,
                                smooth_landmarks=True) as pose:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            found = pose.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)).pose_landmarks
            row = {"frame": len(rows)}
            for i in range(33):
                lm = found.landmark[i] if found else None
                row.update({f"x_{i}": lm.x if lm else 0.0, f"y_{i}": lm.y if lm else 0.0,
                            f"z_{i}": lm.z if lm else 0.0,
                            f"v_{i}": lm.visibility if lm else 0.0})
            row["phase"] = ""
            rows.append(row)
    cap.release()
    return rows


def write_rows(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def difference_px(shipped: Path, rows: list[dict], size: tuple[int, int]) -> np.ndarray:
    """(frames, len(USED)) pixel distance of ``rows``' landmarks from the shipped CSV's."""
    with open(shipped, newline="") as f:
        old = list(csv.DictReader(f))
    if len(old) != len(rows):
        raise SystemExit(f"error: {shipped} has {len(old)} rows, the video {len(rows)} frames")
    w, h = size
    return np.array([[np.hypot((float(a[f"x_{i}"]) - b[f"x_{i}"]) * w,
                               (float(a[f"y_{i}"]) - b[f"y_{i}"]) * h) for i in USED]
                     for a, b in zip(old, rows, strict=True)])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for the CSVs (created)")
    ap.add_argument("--data", default=None,
                    help="the golf_swings folder (default: $KFSTUDIO_SHARED_DATA/golf_swings "
                         "or ../shared/data/golf_swings beside the repository)")
    args = ap.parse_args()
    root = Path(__file__).resolve().parents[1]
    data = Path(args.data) if args.data else (
        Path(os.environ["KFSTUDIO_SHARED_DATA"]) / "golf_swings"
        if os.environ.get("KFSTUDIO_SHARED_DATA") else root.parent / "shared" / "data"
        / "golf_swings")
    if not data.is_dir():
        print(f"error: {data} is absent (--data, or set KFSTUDIO_SHARED_DATA)", file=sys.stderr)
        return 2
    try:
        import cv2
        import mediapipe  # noqa: F401
    except ImportError as exc:
        print(f"error: {exc.name} is not installed here; see this script's docstring",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in LABELLED:
        video = data / f"{name}.mp4"
        cap = cv2.VideoCapture(str(video))
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        cap.release()
        d = difference_px(data / f"{name}_labeled.csv", landmarks(video), size)
        print(f"{name}: this run against the shipped landmarks: median {np.median(d):.2f} px, "
              f"90th percentile {np.percentile(d, 90):.2f} px, largest {d.max():.1f} px",
              flush=True)
    for name in UNLABELLED:
        rows = landmarks(data / name)
        path = out / f"{Path(name).stem}.csv"
        write_rows(path, rows)
        found = sum(r["v_11"] > 0 or r["v_12"] > 0 for r in rows)
        print(f"{name}: {len(rows)} frames, a person on {found}: {path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
