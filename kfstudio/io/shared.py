"""Readers for the real data sets in the shared data folder (when it is present).

The folder is ``../shared/data`` from the repository root, or wherever the environment
variable ``KFSTUDIO_SHARED_DATA`` points.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model import Skeleton
from .truth import Truth

REPO_ROOT = Path(__file__).resolve().parents[2]


class DataMissing(FileNotFoundError):
    """The shared data (or the part asked for) is not on this machine."""


def shared_data_dir() -> Path:
    env = os.environ.get("KFSTUDIO_SHARED_DATA")
    path = Path(env) if env else REPO_ROOT.parent / "shared" / "data"
    if not path.is_dir():
        raise DataMissing(f"shared data folder {path} is absent (set KFSTUDIO_SHARED_DATA)")
    return path


# -- Penn Action --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PennSequence:
    """One Penn Action label file: joints (T, 13, 2) px, visibility (T, 13) bool."""

    seq_id: int
    action: str
    view: str
    joints: np.ndarray
    visibility: np.ndarray
    boxes: np.ndarray
    size: tuple[int, int]  # width, height of the original video


# Penn Action's 13 joints, in its label files' order
PENN_JOINTS = ("head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
               "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")


def penn_to_person(xy: np.ndarray, visible: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Penn Action's 13 joints (T, 13, 2) as the person's 14 (T, 14, 3); neck = mid-shoulders."""
    out = np.zeros((len(xy), len(skeleton.joints), 3))
    for i, name in enumerate(PENN_JOINTS):
        j = skeleton.index(name)
        out[:, j, :2] = xy[:, i]
        out[:, j, 2] = visible[:, i] & np.all(xy[:, i] != 0, axis=1)
    ls, rs = skeleton.index("l_shoulder"), skeleton.index("r_shoulder")
    neck = skeleton.index("neck")
    out[:, neck, :2] = 0.5 * (out[:, ls, :2] + out[:, rs, :2])
    out[:, neck, 2] = out[:, ls, 2] * out[:, rs, 2]
    return out


# Penn Action's label files by folder: tennis_forehand 1984-2140 and tennis_serve 2141-2326
# in one, golf_swing 0789-0954 in the other
PENN_FOLDERS = {"penn_action_tennis": ("tennis_forehand", "tennis_serve"),
                "penn_action_golf": ("golf_swing",)}
PENN_ACTIONS = tuple(a for actions in PENN_FOLDERS.values() for a in actions)


def penn_ids(action: str | None = None) -> list[int]:
    """Sequence ids present, of one action (tennis_forehand 1984-2140, tennis_serve
    2141-2326, golf_swing 789-954) or of every action (None)."""
    if action is not None and action not in PENN_ACTIONS:
        raise ValueError(f"Penn Action has no action {action!r}; choose from {PENN_ACTIONS}")
    ids = []
    for folder, actions in PENN_FOLDERS.items():
        if action is None or action in actions:
            ids += [int(p.stem) for p in (shared_data_dir() / folder).glob("*.mat")]
    ids.sort()
    if action == "tennis_forehand":
        return [i for i in ids if i <= 2140]
    if action == "tennis_serve":
        return [i for i in ids if i > 2140]
    return ids


def read_penn(seq_id: int) -> PennSequence:
    from scipy.io import loadmat

    name = f"{int(seq_id):04d}.mat"
    paths = [shared_data_dir() / folder / name for folder in PENN_FOLDERS]
    path = next((p for p in paths if p.exists()), None)
    if path is None:
        raise DataMissing(f"Penn Action sequence {seq_id} is in none of "
                          f"{', '.join(str(p.parent) for p in paths)}")
    m = loadmat(path, squeeze_me=True)
    x, y = np.atleast_2d(m["x"]).astype(float), np.atleast_2d(m["y"]).astype(float)
    dims = np.asarray(m["dimensions"]).astype(int)
    return PennSequence(int(seq_id), str(m["action"]), str(m["pose"]), np.stack([x, y], axis=-1),
                        np.atleast_2d(m["visibility"]).astype(bool),
                        np.atleast_2d(m["bbox"]).astype(float), (int(dims[1]), int(dims[0])))


# -- Weizmann -------------------------------------------------------------------------------
def read_weizmann_masks(name: str, aligned: bool = False) -> np.ndarray:
    """Masks (T, H, W) bool of one sequence, e.g. ``eli_jack``."""
    from scipy.io import loadmat

    path = shared_data_dir() / "weizmann" / "mask.mat"
    if not path.exists():
        raise DataMissing(f"{path} is absent")
    data = loadmat(path, squeeze_me=True, struct_as_record=False)
    group = data["aligned_masks" if aligned else "original_masks"]
    if not hasattr(group, name):
        raise DataMissing(f"Weizmann sequence {name!r} is not in {path}")
    return np.moveaxis(np.asarray(getattr(group, name)) > 0, -1, 0)


def weizmann_frames_dir(name: str) -> Path:
    folder = shared_data_dir() / "weizmann" / "frames" / name
    if not folder.is_dir():
        raise DataMissing(f"Weizmann frames for {name!r} are not in {folder.parent}")
    return folder


# -- Pose2Sim -------------------------------------------------------------------------------
BODY25B = ("Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow",
           "LWrist", "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "Neck",
           "Head", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel")
# kfstudio joint -> BODY_25B joint
POSE2SIM_MAP = {"head": "Head", "neck": "Neck", "r_shoulder": "RShoulder",
                "l_shoulder": "LShoulder", "r_elbow": "RElbow", "l_elbow": "LElbow",
                "r_wrist": "RWrist", "l_wrist": "LWrist", "r_hip": "RHip", "l_hip": "LHip",
                "r_knee": "RKnee", "l_knee": "LKnee", "r_ankle": "RAnkle", "l_ankle": "LAnkle"}
MIN_CONFIDENCE = 0.3


def pose2sim_video(cam: int = 1) -> Path:
    path = shared_data_dir() / "pose2sim" / "videos" / f"cam{cam:02d}.mp4"
    if not path.exists():
        raise DataMissing(f"{path} is absent")
    return path


def follow_person(frames: list[list[np.ndarray]], min_confidence: float = MIN_CONFIDENCE,
                  gate: float = 0.25) -> list[np.ndarray | None]:
    """The subject's keypoints (K, 3) in each frame (None where nobody is).

    ``frames``: per frame, each detected person's keypoints (K, 3) as x, y, confidence.
    The subject starts as the person with the highest mean confidence in the first frame
    anyone is seen. In later frames it is every detection near where the subject was last
    seen - the median distance of the joints both saw confidently within ``gate`` x the
    subject's extent, or else the nearest detection - each joint from the most confident of
    them: a bystander detected more confidently for a frame is not taken for the subject,
    and a subject the detector split in two (upper and lower body as two people) is joined
    again. Both happen in the Pose2Sim demo's cam01 at frame 37, where choosing by
    confidence alone jumped to the bystander and back."""
    out: list[np.ndarray | None] = []
    last = None
    for people in frames:
        if not people:
            out.append(None)
            continue
        if last is None:
            subject = max(people, key=lambda p: float(p[:, 2].mean()))
        else:
            seen = last[last[:, 2] >= min_confidence, :2]
            extent = float(np.ptp(seen, axis=0).max()) if len(seen) >= 2 else 0.0
            offsets = [_offset(p, last, min_confidence) for p in people]
            near = [p for p, o in zip(people, offsets, strict=True) if o <= gate * extent]
            if not near:
                near = [people[int(np.argmin(offsets))]]
            stack = np.stack(near)  # (people, K, 3)
            subject = stack[np.argmax(stack[:, :, 2], axis=0), np.arange(stack.shape[1])]
        out.append(subject)
        last = np.where((subject[:, 2] >= min_confidence)[:, None], subject,
                        last if last is not None else subject)
    return out


def _offset(person: np.ndarray, last: np.ndarray, min_confidence: float) -> float:
    both = (person[:, 2] >= min_confidence) & (last[:, 2] >= min_confidence)
    if not both.any():
        return float("inf")
    return float(np.median(np.hypot(*(person[both, :2] - last[both, :2]).T)))


def joint_boxes(joints: np.ndarray, size: tuple[int, int], pad: float = 0.15) -> np.ndarray:
    """(N, 4) per frame the box of the seen joints (N, J, 3), padded by ``pad`` x its longer
    side and clipped to the image ``size`` (w, h); zeros where no joint is seen."""
    boxes = np.zeros((len(joints), 4))
    for f in range(len(joints)):
        seen = joints[f, joints[f, :, 2] > 0, :2]
        if len(seen):
            lo, hi = seen.min(axis=0), seen.max(axis=0)
            d = pad * (hi - lo).max()
            boxes[f] = [max(lo[0] - d, 0), max(lo[1] - d, 0), min(hi[0] + d, size[0]),
                        min(hi[1] + d, size[1])]
    return boxes


def read_pose2sim_keypoints(cam: int, fps: float, size: tuple[int, int],
                            scale: float = 1.0) -> Truth:
    """OpenPose BODY_25B keypoints of one camera as a Truth marked as an estimator's output.

    The subject is followed from frame to frame (``follow_person``: a bystander is visible
    in cam01 and cam02); joints under MIN_CONFIDENCE get v = 0.
    """
    folder = shared_data_dir() / "pose2sim" / "pose_openpose_body25b"
    cam_dirs = sorted(folder.glob(f"cam{cam}_json")) or sorted(folder.glob(f"cam{cam:02d}*"))
    if not cam_dirs:
        raise DataMissing(f"no keypoints for camera {cam} in {folder}")
    files = sorted(cam_dirs[0].glob("*.json"))
    skeleton = Skeleton.person()
    idx = [BODY25B.index(POSE2SIM_MAP[name]) for name in skeleton.joints]
    joints = np.zeros((len(files), len(idx), 3))
    frames = [[np.asarray(p["pose_keypoints_2d"], float).reshape(-1, 3)
               for p in json.loads(path.read_text())["people"]] for path in files]
    for f, subject in enumerate(follow_person(frames)):
        if subject is None:
            continue
        best = subject[idx]
        joints[f, :, :2] = best[:, :2] * scale
        joints[f, :, 2] = np.where(best[:, 2] >= MIN_CONFIDENCE, 2, 0)
    boxes = joint_boxes(joints, size)
    source = {"kind": "estimator", "estimator": "OpenPose BODY_25B (from Pose2Sim demo)",
              "note": "a pose estimator's output: a reference, not ground truth"}
    return Truth(fps, size[0], size[1], skeleton.joints, skeleton.edges, joints, boxes, (), source)


# -- golf swings (MediaPipe Pose landmarks, hand-labelled phases) ----------------------------
GOLF_SWINGS = (1, 2, 3)  # the labelled swings, three golfers
GOLF_PHASES = ("Takeaway", "Backswing", "Downswing", "Follow-through")  # phase starts
# kfstudio joint -> MediaPipe Pose landmark (33; 0 nose, 11/12 left/right shoulder, ...);
# the neck is the shoulders' midpoint, as OpenPose's is
MEDIAPIPE_MAP = {"head": 0, "r_shoulder": 12, "l_shoulder": 11, "r_elbow": 14, "l_elbow": 13,
                 "r_wrist": 16, "l_wrist": 15, "r_hip": 24, "l_hip": 23, "r_knee": 26,
                 "l_knee": 25, "r_ankle": 28, "l_ankle": 27}
MEDIAPIPE_VISIBLE = 0.5


@dataclass(frozen=True, eq=False)
class GolfSwing:
    """One labelled swing: its video, the pose estimator's joints as a Truth (the phase
    starts as its events) and the phase starts by name (0-based frames)."""

    number: int
    video: Path
    truth: Truth
    phases: dict[str, int]


def read_golf_swing(number: int) -> GolfSwing:
    """``golf_swings/swingN``: MediaPipe's 33 landmarks (x, y normalised to the image) mapped
    to the person skeleton; a landmark under MEDIAPIPE_VISIBLE visibility gets v = 0."""
    folder = shared_data_dir() / "golf_swings"
    video, labels = folder / f"swing{number}.mp4", folder / f"swing{number}_labeled.csv"
    if not video.exists() or not labels.exists():
        raise DataMissing(f"golf swing {number} is not in {folder}")
    truth, starts = read_mediapipe_csv(video, labels)
    return GolfSwing(number, video, truth, starts)


def read_mediapipe_csv(video: Path, labels: Path) -> tuple[Truth, dict[str, int]]:
    """A video's MediaPipe Pose landmarks in the golf swings' CSV layout (one row per frame:
    ``frame``, ``x_i, y_i, z_i, v_i`` for i = 0..32 with x, y normalised to the image, and
    an optional ``phase``) as a Truth of the person skeleton, and the phase starts found in
    it (-1 for a phase it never names). A landmark under MEDIAPIPE_VISIBLE visibility, or
    a frame where the estimator found nobody (all zeros), gets v = 0."""
    import csv

    import cv2

    cap = cv2.VideoCapture(str(video))
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
    cap.release()
    if not w or not h:
        raise ValueError(f"{video} cannot be read as a video")
    with open(labels, newline="") as f:
        rows = list(csv.DictReader(f))
    used = sorted(MEDIAPIPE_MAP.values())  # the landmarks the person skeleton reads
    needed = [f"{c}_{i}" for i in used for c in "xyv"]
    missing = [k for k in needed if rows and k not in rows[0]]
    if not rows or missing:
        raise ValueError(f"{labels}: not MediaPipe landmarks in the golf swings' layout "
                         f"(missing columns {missing[:4] or 'and rows'})")
    skeleton = Skeleton.person()
    joints = np.zeros((len(rows), len(skeleton.joints), 3))
    phase = []
    for t, row in enumerate(rows):
        lm = {i: (float(row[f"x_{i}"]) * w, float(row[f"y_{i}"]) * h, float(row[f"v_{i}"]))
              for i in used}
        for j, name in enumerate(skeleton.joints):
            if name == "neck":
                a, b = lm[11], lm[12]
                x, y, v = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2, min(a[2], b[2])
            else:
                x, y, v = lm[MEDIAPIPE_MAP[name]]
            joints[t, j] = (x, y, 2 if v >= MEDIAPIPE_VISIBLE else 0)
        phase.append(row.get("phase", ""))
    starts = {p: next((t for t, q in enumerate(phase) if q == p), -1) for p in GOLF_PHASES}
    boxes = joint_boxes(joints, (w, h))
    events = tuple((f, p) for p, f in starts.items() if f >= 0)
    source = {"kind": "estimator", "estimator": f"MediaPipe Pose ({Path(labels).name})",
              "note": "a pose estimator's output: a reference, not ground truth"}
    truth = Truth(fps, w, h, skeleton.joints, skeleton.edges, joints, boxes, events, source)
    return truth, starts
