"""The sequences of the accuracy report: what is tracked or recognised, with which key frames.

Every case is made here with fixed seeds, so two runs give the same frames. Cases that need
the shared data folder (Penn Action, Weizmann) raise ``DataMissing`` when it is absent and
the report says they were skipped.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis import library_from_truth, own_keyframes, phase_library
from ..io import Truth, open_video, read_masks, read_truth, write_masks, write_truth, write_video
from ..io.library import read_library
from ..io.shared import DataMissing, penn_ids
from ..model import Library
from ..synth.camera import pan_sequence
from ..synth.sequence import make_sequence

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data" / "forehand"
POSE2SIM = ROOT / "sample_data" / "pose2sim_cam01"

QUICK_FRAMES = {"sample": 100, "pose2sim": 50}  # --quick: the first frames only
RENDER_SEEDS = {"quick": (11,), "full": (11, 12, 13)}
RENDER_SECONDS = {"quick": 4.0, "full": 20.0}
MIXED_SEED, MIXED_SECONDS = 14, 40.0
MIXED_STROKES = ("forehand", "serve", "backhand", "forehand", "backhand", "serve", "forehand",
                 "forehand", "serve", "backhand", "forehand", "serve")
PENN_KEY_PLAYER = 1985  # key frames from this player's stroke (back view) ...
PENN_TARGETS = {"quick": (2000,), "full": (2000, 2080, 2120, 2030, 2060, 2100)}  # ... tracked here
# recognition with the key player's stroke on real stroke motion of other players: back-view
# forehands of four players used nowhere else, among back-view serves of three, in a row;
# seen as rendered, through a moving virtual camera, and in slow motion (0.5x)
PENN_STROKES = (1991, 2141, 1998, 2154, 2007, 2158, 2010)
PENN_STROKES_QUICK = (1991, 2141, 1998)
PENN_STROKES_SEED = 41
PENN_SLOW = 0.5
# the other strokes' key frames (several libraries at once: every stroke labelled, a
# backhand claimed by the backhand library, not reported as a forehand): upper-body key
# frames of a backhand and a serve of a render of this seed (one of the benchmarks' tuning
# seeds, none of the report's recognition renders), at the forehand key frames' offsets
# scaled by the stroke's times in the renderer (synth.motion.STROKES)
# golf: Penn Action swings rendered with a club on a course, seen from behind (Penn's
# "back" view, as the real swings are filmed down the line); key frames from one golfer at
# the address, the top of the backswing, the impact and the finish, tracked on six others.
# None of these was looked at while setting a parameter: all held out
PENN_GOLF_KEY = 789
PENN_GOLF_TARGETS = {"quick": (810,), "full": (810, 840, 870, 900, 926, 947)}
PENN_GOLF_PHASES = ("address", "top", "impact", "finish")
STROKE_LIBRARY_SEED = 31
OTHER_STROKES = ("backhand", "serve")
POSE2SIM_KEYFRAMES = (0, 1 / 3, 2 / 3, 1)  # x the last frame; the nearest frames with
# every joint seen are used


@dataclass(frozen=True, eq=False)
class Case:
    """A video with its reference joints and events and the key frames used on it.

    Attributes:
        name: short label used in tables and file names.
        video: the video file (its file name differs from every key frame's source unless
            the key frames were taken from it).
        truth: reference joints (exact for rendered videos, an estimator's for Pose2Sim).
        library: the key frames.
        note: where the key frames come from.
        exclude: frames not scored (the key frames' own frames, the initialisation frame).
        given_boxes: also run kfstudio with regions of interest from the reference joints.
        tuned_on: whether parameters were set by hand looking at this sequence (the
            report names them; the others are held out).
    """

    name: str
    video: Path
    truth: Truth
    library: Library
    note: str
    exclude: tuple[int, ...] = ()
    given_boxes: bool = False
    tuned_on: bool = False

    def scored_frames(self) -> np.ndarray:
        keep = np.ones(self.truth.n_frames, bool)
        keep[[f for f in self.exclude if 0 <= f < len(keep)]] = False
        return np.flatnonzero(keep)


def trimmed(folder: Path, out: Path, n_frames: int) -> tuple[Path, Truth]:
    """The first ``n_frames`` of a sequence folder (video.mp4, truth.json, masks.npz)."""
    out.mkdir(parents=True, exist_ok=True)
    truth = read_truth(folder / "truth.json")
    n = min(n_frames, truth.n_frames)
    with open_video(folder / "video.mp4") as video:
        fps, size = video.fps, video.size
        write_video(out / "video.mp4", (video[i] for i in range(n)), fps, size)
    cut = Truth(truth.fps, truth.width, truth.height, truth.joint_names, truth.edges,
                truth.joints[:n], truth.boxes[:n], tuple(e for e in truth.events if e[0] < n),
                truth.source)
    write_truth(out / "truth.json", cut)
    if (folder / "masks.npz").exists():
        write_masks(out / "masks.npz", read_masks(folder / "masks.npz")[:n])
    return out / "video.mp4", cut


def sample_case(work: Path, quick: bool) -> Case:
    """The shipped sample with its library (key frames from its first forehand)."""
    library = read_library(SAMPLE / "library.kfl")
    if quick:
        video, truth = trimmed(SAMPLE, work / "sample", QUICK_FRAMES["sample"])
    else:
        video, truth = SAMPLE / "video.mp4", read_truth(SAMPLE / "truth.json")
    return Case("sample", video, truth, library,
                "its own library: 4 upper + 4 lower key frames of its first forehand",
                (0, *sorted(own_keyframes(library, video))), tuned_on=True)


def render(work: Path, name: str, **synth) -> tuple[Path, Truth, Path]:
    """Render a sequence (``make_sequence`` arguments) into work/name; the video is renamed
    to name.mp4 so that no key frame taken elsewhere is mistaken for one of its frames."""
    folder = work / name
    truth = make_sequence(folder, progress=False, **synth)
    video = folder / f"{name}.mp4"
    shutil.move(folder / "video.mp4", video)
    return video, truth, folder / "masks.npz"


def rendered_recognition_cases(work: Path, quick: bool) -> list[Case]:
    """Procedural tennis renders (other seeds: other strokes, clothes and court) recognised
    with the sample's library."""
    library = read_library(SAMPLE / "library.kfl")
    mode = "quick" if quick else "full"
    out = []
    for seed in RENDER_SEEDS[mode]:
        strokes = ["forehand"] * 2 if quick else None  # a short clip still has a forehand
        video, truth, _ = render(work, f"render{seed}", seconds=RENDER_SECONDS[mode],
                                 seed=seed, strokes=strokes)
        out.append(Case(f"render seed {seed}", video, truth, library,
                        "the sample's library (key frames from another video)"))
    if not quick:
        # other actions must not fire: forehands among backhands, serves and the ready pose,
        # every event labelled (the figures count forehand detections on the others)
        video, truth, _ = render(work, f"mixed{MIXED_SEED}", seconds=MIXED_SECONDS,
                                 seed=MIXED_SEED, strokes=list(MIXED_STROKES))
        out.append(Case(f"mixed strokes, seed {MIXED_SEED}", video, truth, library,
                        "the sample's library; forehands among backhands and serves"))
    return out


def _penn_key_render(work: Path) -> Path:
    """The key player's stroke rendered once per work folder: its video."""
    if PENN_KEY_PLAYER not in set(penn_ids("tennis_forehand")):
        raise DataMissing(f"Penn Action sequence {PENN_KEY_PLAYER} (the key player) is absent")
    video = work / f"penn{PENN_KEY_PLAYER}" / f"penn{PENN_KEY_PLAYER}.mp4"
    if not video.exists():
        video, _, _ = render(work, f"penn{PENN_KEY_PLAYER}", motion=f"penn:{PENN_KEY_PLAYER}",
                             seed=3)
    return video


def penn_key_library(work: Path) -> Library:
    """Key frames from the key player's rendered stroke (four phases, upper and lower)."""
    video = _penn_key_render(work)
    return phase_library(video, video.parent / "truth.json", video.parent / "masks.npz")


CONTACT_AFTER = 6  # frames (0.24 s at 25 fps): the contact library's second key frame


def penn_contact_library(work: Path) -> Library:
    """Key frames of the key player's stroke at its contact (the striking wrist's speed
    peak, ``synth.motion.contact_frame``) and CONTACT_AFTER frames later, upper and lower:
    ``detect`` with it reports contacts."""
    video = _penn_key_render(work)
    truth = read_truth(video.parent / "truth.json")
    contact = int(truth.event_frames("forehand_contact")[0])
    after = min(contact + CONTACT_AFTER, truth.n_frames - 1)
    specs = [(f"{half}_{name}", f, half) for half in ("upper", "lower")
             for name, f in (("contact", contact), ("after", after))]
    return library_from_truth(video, video.parent / "truth.json", video.parent / "masks.npz",
                              specs)


def stroke_libraries(work: Path) -> dict[str, Library]:
    """A library per stroke of ``OTHER_STROKES`` (key frames named STROKE_start, _backswing,
    _contact, _follow; upper body), from one render of ``STROKE_LIBRARY_SEED`` playing each
    once; the key frames' offsets are the sample library's forehand offsets scaled by the
    stroke's phase times over the forehand's."""
    from ..synth.motion import STROKES

    sample = read_library(SAMPLE / "library.kfl")
    upper = [k for k in sample.keyframes if k.half == "upper"]
    fh_offsets = [k.frame - upper[0].frame for k in upper]
    fh_times = np.cumsum(STROKES["forehand"][1])[:3]
    video, truth, masks = render(work, f"strokes{STROKE_LIBRARY_SEED}", seconds=8.0,
                                 seed=STROKE_LIBRARY_SEED, strokes=list(OTHER_STROKES))
    out = {}
    for stroke in OTHER_STROKES:
        start = int(truth.event_frames(f"{stroke}_start")[0])
        times = np.cumsum(STROKES[stroke][1])[:3]
        offsets = [0] + [int(round(o * t / f)) for o, t, f in
                         zip(fh_offsets[1:], times, fh_times, strict=True)]
        specs = [(f"{stroke}_{phase}", start + o, "upper") for phase, o in
                 zip(("start", "backswing", "contact", "follow"), offsets, strict=True)]
        out[stroke] = library_from_truth(video, video.parent / "truth.json", masks, specs)
    return out


def penn_cases(work: Path, quick: bool) -> list[Case]:
    """Rendered Penn Action forehands of several players (each its own clothes and court),
    all tracked with key frames from one player's stroke (four phases, upper and lower)."""
    available = set(penn_ids("tennis_forehand"))
    library = penn_key_library(work)
    out = []
    for seq in PENN_TARGETS["quick" if quick else "full"]:
        if seq not in available:
            continue
        video, truth, _ = render(work, f"penn{seq}", motion=f"penn:{seq}", seed=seq)
        out.append(Case(f"penn {seq}", video, truth, library,
                        f"key frames from Penn {PENN_KEY_PLAYER}'s stroke (another player)",
                        (0,), given_boxes=True))
    return out


def penn_golf_library(work: Path, seq: int = PENN_GOLF_KEY) -> Library:
    """Key frames of one rendered Penn golf swing at PENN_GOLF_PHASES (its first frame, the
    top of the backswing, the impact (``synth.motion.golf_frames``) and its last frame
    before the held pose), upper and lower; named e.g. upper_top."""
    if seq not in set(penn_ids("golf_swing")):
        raise DataMissing(f"Penn Action golf swing {seq} is absent")
    video = work / f"golf{seq}" / f"golf{seq}.mp4"
    if not video.exists():
        video, _, _ = render(work, f"golf{seq}", motion=f"penn:{seq}", seed=seq)
    truth = read_truth(video.parent / "truth.json")
    start = int(truth.event_frames("swing_start")[0])
    frames = (start, int(truth.event_frames("swing_top")[0]),
              int(truth.event_frames("swing_impact")[0]), truth.n_frames - 1 - start)
    specs = [(f"{half}_{name}", f, half) for half in ("upper", "lower")
             for name, f in zip(PENN_GOLF_PHASES, frames, strict=True)]
    return library_from_truth(video, video.parent / "truth.json", video.parent / "masks.npz",
                              specs)


def penn_golf_cases(work: Path, quick: bool, library: Library | None = None,
                    targets: tuple[int, ...] | None = None) -> list[Case]:
    """Rendered Penn golf swings of several golfers (each its own clothes and course),
    tracked with key frames from another golfer's swing (``library``, default
    ``penn_golf_library``); ``targets`` the swings (default PENN_GOLF_TARGETS)."""
    available = set(penn_ids("golf_swing"))
    library = library or penn_golf_library(work)
    out = []
    for seq in targets or PENN_GOLF_TARGETS["quick" if quick else "full"]:
        if seq not in available:
            continue
        video, truth, _ = render(work, f"golf{seq}", motion=f"penn:{seq}", seed=seq)
        out.append(Case(f"penn golf {seq}", video, truth, library,
                        f"key frames from Penn golfer {PENN_GOLF_KEY}'s swing (another golfer)",
                        (0,), given_boxes=True))
    return out


def penn_recognition_cases(work: Path, quick: bool) -> list[Case]:
    """Forehands of other players among serves (``PENN_STROKES``: real stroke motion from
    Penn Action, rendered in a row), recognised with the key player's key frames: as
    rendered, through a moving virtual camera and (full only) in slow motion."""
    ids = PENN_STROKES_QUICK if quick else PENN_STROKES
    missing = sorted(set(ids) - set(penn_ids()))
    if missing:
        raise DataMissing(f"Penn Action sequences {missing} are absent")
    library = penn_key_library(work)
    motion = "penn:" + "+".join(map(str, ids))
    n_serves = sum(i > 2140 for i in ids)
    note = (f"key frames from Penn {PENN_KEY_PLAYER}'s stroke; forehands of "
            f"{len(ids) - n_serves} other players among {n_serves} serve"
            f"{'s' if n_serves != 1 else ''}")
    video, truth, _ = render(work, "pennrec", motion=motion, seed=PENN_STROKES_SEED)
    out = [Case("penn strokes", video, truth, library, note)]
    truth = pan_sequence(video.parent, work / "pennrec_pan", seed=PENN_STROKES_SEED,
                         video_name=video.name)
    out.append(Case("penn strokes panned", work / "pennrec_pan" / "video.mp4", truth, library,
                    note + ", virtual camera"))
    if not quick:
        video, truth, _ = render(work, "pennrec_slow", motion=motion, seed=PENN_STROKES_SEED,
                                 slow=PENN_SLOW)
        out.append(Case(f"penn strokes slow {PENN_SLOW}x", video, truth, library,
                        note + f", slow motion {PENN_SLOW}x"))
    return out


def pose2sim_case(work: Path, quick: bool) -> Case:
    """The shipped Pose2Sim clip (real lab video) with 4 key frames, upper and lower, taken
    with the OpenPose reference joints; no silhouettes, so background edges stay in."""
    if quick:
        video, truth = trimmed(POSE2SIM, work / "pose2sim", QUICK_FRAMES["pose2sim"])
    else:
        video, truth = POSE2SIM / "video.mp4", read_truth(POSE2SIM / "truth.json")
    full = np.flatnonzero((truth.joints[:, :, 2] > 0).all(axis=1))
    frames = sorted({int(full[np.argmin(np.abs(full - f * (truth.n_frames - 1)))])
                     for f in POSE2SIM_KEYFRAMES})
    specs = [(f"{half}_{f}", f, half) for half in ("upper", "lower") for f in frames]
    library = library_from_truth(video, video.parent / "truth.json", None, specs)
    return Case("pose2sim cam01", video, truth, library,
                f"{len(frames)} key frames (frames {', '.join(map(str, frames))}) with "
                "OpenPose's joints", (0, *frames), tuned_on=True)


def own_keyframe_case(name: str, video: Path, truth: Truth, note: str, n_keys: int = 4,
                      tuned_on: bool = False) -> Case:
    """A case with ``n_keys`` of the video's own key frames (upper and lower) spread evenly,
    at the nearest frames whose joints are all seen."""
    full = np.flatnonzero((truth.joints[:, :, 2] > 0).all(axis=1))
    if len(full) == 0:
        raise ValueError(f"{name}: no frame shows every joint")
    frames = sorted({int(full[np.argmin(np.abs(full - f * (truth.n_frames - 1)))])
                     for f in np.linspace(0, 1, n_keys)})
    specs = [(f"{half}_{f}", f, half) for half in ("upper", "lower") for f in frames]
    masks = video.parent / "masks.npz"
    library = library_from_truth(video, video.parent / "truth.json",
                                 masks if masks.exists() else None, specs)
    return Case(name, video, truth, library,
                f"{len(frames)} own key frames (frames {', '.join(map(str, frames))}); {note}",
                (0, *frames), tuned_on=tuned_on)


def pose2sim_clip(cam: int, out: Path) -> Path:
    """Camera ``cam`` of the Pose2Sim demo scaled like the shipped clip (needs the shared
    data), as a sequence folder."""
    from ..io.shared import pose2sim_video, read_pose2sim_keypoints

    out.mkdir(parents=True, exist_ok=True)
    with open_video(pose2sim_video(cam), max_side=480) as video:
        size, fps = video.size, video.fps
        write_video(out / "video.mp4", iter(video), fps, size)
    write_truth(out / "truth.json", read_pose2sim_keypoints(cam, fps, size,
                                                             scale=size[1] / 1920))
    return out


def camera_motion_cases(work: Path, quick: bool) -> list[Case]:
    """Own key frames on clips seen through a moving virtual camera (pan, zoom, shake,
    motion blur; ``synth.camera``): the Pose2Sim clip (real pixels, tuned on), other
    Pose2Sim cameras (real pixels, held out; need the shared data) and a new render."""
    out = []
    p2s = POSE2SIM
    if quick:
        _, _ = trimmed(POSE2SIM, work / "pose2sim_q", QUICK_FRAMES["pose2sim"])
        p2s = work / "pose2sim_q"
    truth = pan_sequence(p2s, work / "p2s1_pan", seed=1)
    out.append(own_keyframe_case("pose2sim cam01 panned", work / "p2s1_pan" / "video.mp4",
                                 truth, "real pixels, virtual pan/zoom/shake/blur",
                                 tuned_on=True))
    if quick:
        return out
    for cam in (2, 3):
        try:
            folder = pose2sim_clip(cam, work / f"p2s{cam}")
        except DataMissing:
            break
        truth = pan_sequence(folder, work / f"p2s{cam}_pan", seed=cam)
        out.append(own_keyframe_case(f"pose2sim cam{cam:02d} panned",
                                     work / f"p2s{cam}_pan" / "video.mp4", truth,
                                     "real pixels, virtual camera; held out"))
    make_sequence(work / "render21", progress=False, seconds=12.0, seed=21, pan=0.0)
    truth = pan_sequence(work / "render21", work / "render21_pan", seed=21)
    out.append(own_keyframe_case("render seed 21 panned", work / "render21_pan" / "video.mp4",
                                 truth, "rendered, virtual camera; held out"))
    return out
