"""Joint trajectories: a procedural tennis player, and real Penn Action strokes retargeted.

Poses are built from a few body angles (image convention: 0 deg = +x, 90 deg = down, y down)
on a front-facing, right-handed figure about ``height`` px tall; the player's right side is
on the image's left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..io.shared import PENN_JOINTS
from ..model import Skeleton

FPS = 25.0
SKELETON = Skeleton.person()
J = {name: i for i, name in enumerate(SKELETON.joints)}

# body proportions, times the figure height
TORSO, NECK_HEAD, SHOULDER, HIP = 0.30, 0.075, 0.11, 0.075
UPPER_ARM, FOREARM, THIGH, SHIN = 0.16, 0.15, 0.24, 0.24

# angle set of a pose: lean and twist (rad-like units in degrees), limb angles in degrees
ANGLES = ("lean", "twist", "r_ua", "r_fa", "l_ua", "l_fa", "r_th", "r_sh", "l_th", "l_sh", "drop")

STANDBY = dict(lean=0, twist=0, r_ua=105, r_fa=40, l_ua=75, l_fa=140,
               r_th=100, r_sh=92, l_th=80, l_sh=88, drop=8)
# key poses of the strokes; the forehand swings the right arm from the player's right
# (image left) across the front to a follow-through over the left shoulder
FOREHAND = (
    dict(lean=-3, twist=-45, r_ua=160, r_fa=195, l_ua=20, l_fa=5, drop=12),  # backswing
    dict(lean=2, twist=0, r_ua=100, r_fa=55, l_ua=60, l_fa=100, drop=14),  # contact
    dict(lean=5, twist=45, r_ua=-50, r_fa=-150, l_ua=110, l_fa=80, drop=10),  # follow-through
)
FOREHAND_TIMES = (0.50, 0.20, 0.25, 0.55)  # s: to backswing, contact, follow, back to standby
BACKHAND = (
    dict(lean=3, twist=45, r_ua=45, r_fa=15, l_ua=50, l_fa=25, drop=12),  # backswing
    dict(lean=0, twist=0, r_ua=95, r_fa=150, l_ua=85, l_fa=150, drop=14),  # contact
    dict(lean=-5, twist=-40, r_ua=220, r_fa=250, l_ua=140, l_fa=200, drop=10),  # follow
)
BACKHAND_TIMES = (0.50, 0.20, 0.25, 0.55)
# the serve: racket arm out and bent up behind the head while the left arm tosses (trophy),
# fully stretched overhead at contact, then down across the body to the player's left;
# the racket arm turns once round (angles past 360), so its return to standby goes on
# forward (TURNS) instead of winding back over the head
SERVE = (
    dict(lean=-6, twist=-20, r_ua=190, r_fa=262, l_ua=-80, l_fa=-85, drop=18),  # trophy
    dict(lean=3, twist=0, r_ua=265, r_fa=268, l_ua=40, l_fa=80, drop=0),  # contact
    dict(lean=10, twist=30, r_ua=420, r_fa=450, l_ua=80, l_fa=120, drop=10),  # follow
)
SERVE_TIMES = (0.70, 0.25, 0.30, 0.60)
STROKES = {"forehand": (FOREHAND, FOREHAND_TIMES), "backhand": (BACKHAND, BACKHAND_TIMES),
           "serve": (SERVE, SERVE_TIMES)}
# per stroke: the whole turns its limbs end up past standby
TURNS = {"serve": {"r_ua": 360.0, "r_fa": 360.0}}


def pose_from_angles(a: dict, pelvis, height: float) -> np.ndarray:
    """(14, 2) joint positions from an angle set (see ANGLES) and the pelvis position."""
    def ray(origin, deg, length):
        t = np.deg2rad(deg)
        return origin + length * height * np.array([np.cos(t), np.sin(t)])

    out = np.zeros((len(SKELETON.joints), 2))
    pelvis = np.asarray(pelvis, dtype=np.float64) + [0.0, a["drop"]]
    twist = np.deg2rad(a["twist"])
    neck = ray(pelvis, -90 + a["lean"], TORSO)
    out[J["neck"]] = neck
    out[J["head"]] = ray(neck, -90 + 1.5 * a["lean"], NECK_HEAD + 0.04)
    half = SHOULDER * height * np.cos(twist)
    out[J["r_shoulder"]] = neck + [-half, 2.0 * np.sin(twist)]
    out[J["l_shoulder"]] = neck + [half, -2.0 * np.sin(twist)]
    hip_half = HIP * height * np.cos(0.5 * twist)
    out[J["r_hip"]] = pelvis + [-hip_half, 0.0]
    out[J["l_hip"]] = pelvis + [hip_half, 0.0]
    for side in ("r", "l"):
        out[J[f"{side}_elbow"]] = ray(out[J[f"{side}_shoulder"]], a[f"{side}_ua"], UPPER_ARM)
        out[J[f"{side}_wrist"]] = ray(out[J[f"{side}_elbow"]], a[f"{side}_fa"], FOREARM)
        out[J[f"{side}_knee"]] = ray(out[J[f"{side}_hip"]], a[f"{side}_th"], THIGH)
        out[J[f"{side}_ankle"]] = ray(out[J[f"{side}_knee"]], a[f"{side}_sh"], SHIN)
    return out


def _ease(u: np.ndarray) -> np.ndarray:
    return u * u * (3 - 2 * u)


IMPLEMENTS = ("racket", "club", "none")


@dataclass(frozen=True)
class Motion:
    """Joint trajectories with what happened when.

    Attributes:
        joints: (T, 14, 2) float64 px, NaN where a joint is absent.
        events: (frame, label) of the first frame of every stroke ("forehand_start"), and
            for a Penn Action stroke its contact too ("forehand_contact", ``contact_frame``)
            or, for a golf swing, its top of the backswing and impact ("swing_top",
            "swing_impact", ``golf_frames``).
        implement: what the hands hold: "racket" (the right hand), "club" (both) or "none".
    """

    joints: np.ndarray
    events: tuple[tuple[int, str], ...]
    implement: str = "racket"

    def __post_init__(self):
        if self.implement not in IMPLEMENTS:
            raise ValueError(f"implement must be one of {IMPLEMENTS}, got {self.implement!r}")


def procedural_tennis(
    seconds: float, rng: np.random.Generator, *, height: float = 200.0, centre=(240.0, 160.0),
    strokes: list[str] | None = None, gap=(0.8, 1.6),
) -> Motion:
    """Standby with forehand, backhand and serve strokes, varied speed and amplitude, body
    sway.

    Args:
        strokes: the strokes in order ("forehand", "backhand", "serve"); default: random
            forehands and backhands, about three forehands per backhand.
        gap: range of the standby time before each stroke, s.
    """
    n = max(int(round(seconds * FPS)), 1)
    keys = [(0.0, STANDBY)]
    events = []
    # whole turns (360 deg) added to every later key: a serve's arm ends one turn on, so
    # the standby after it is the same pose at angles one turn higher (no rewinding)
    offset = dict.fromkeys(ANGLES, 0.0)

    def shifted(pose: dict) -> dict:
        return {a: pose[a] + offset[a] for a in ANGLES}

    t = rng.uniform(*gap)
    k = 0
    while True:
        if strokes is not None and k >= len(strokes):
            break
        kind = strokes[k] if strokes is not None else (
            "forehand" if rng.random() < 0.75 else "backhand")
        poses, times = STROKES[kind]
        speed = rng.uniform(0.85, 1.2)
        amp = rng.uniform(0.85, 1.1)
        total = sum(times) / speed
        if t + total > seconds - 0.2:
            break
        keys.append((t, shifted(STANDBY)))
        events.append((int(np.ceil(t * FPS)), f"{kind}_start"))
        tt = t
        for pose, dt in zip(poses, times, strict=False):
            tt += dt / speed
            keys.append((tt, shifted({a: STANDBY[a] + amp * (pose.get(a, STANDBY[a])
                                                            - STANDBY[a]) for a in ANGLES})))
        for a, turn in TURNS.get(kind, {}).items():
            offset[a] += turn
        tt += times[-1] / speed
        keys.append((tt, shifted(STANDBY)))
        t = tt + rng.uniform(*gap)
        k += 1
    keys.append((max(seconds, keys[-1][0] + 1e-3), shifted(STANDBY)))
    times_k = np.array([kt for kt, _ in keys])
    values = np.array([[p[a] for a in ANGLES] for _, p in keys], dtype=np.float64)
    frame_t = np.arange(n) / FPS
    seg = np.clip(np.searchsorted(times_k, frame_t, side="right") - 1, 0, len(keys) - 2)
    u = _ease(np.clip((frame_t - times_k[seg]) / (times_k[seg + 1] - times_k[seg]), 0, 1))
    angles = values[seg] + (values[seg + 1] - values[seg]) * u[:, None]
    phase = rng.uniform(0, 2 * np.pi, 2)
    sway = np.column_stack([4.0 * np.sin(2 * np.pi * frame_t / 2.3 + phase[0]),
                            1.5 * np.sin(2 * np.pi * frame_t / 0.9 + phase[1])])
    joints = np.stack([
        pose_from_angles(dict(zip(ANGLES, angles[f], strict=True)), np.add(centre, sway[f]),
                         height)
        for f in range(n)
    ])
    return Motion(joints, tuple(events))


PENN_FPS = 30.0
# our bones as (parent, child, length / height); the shoulders and hips hang off the
# neck and pelvis with half widths
_BONES = (("neck", "head", NECK_HEAD + 0.04), ("r_shoulder", "r_elbow", UPPER_ARM),
          ("r_elbow", "r_wrist", FOREARM), ("l_shoulder", "l_elbow", UPPER_ARM),
          ("l_elbow", "l_wrist", FOREARM), ("r_hip", "r_knee", THIGH),
          ("r_knee", "r_ankle", SHIN), ("l_hip", "l_knee", THIGH), ("l_knee", "l_ankle", SHIN))


def _fill_gaps(track: np.ndarray) -> np.ndarray:
    """Linear interpolation over time of NaN entries of a (T, 2) track (edges held)."""
    ok = np.all(np.isfinite(track), axis=1)
    if ok.all() or not ok.any():
        return track
    t = np.arange(len(track))
    return np.column_stack([np.interp(t, t[ok], track[ok, c]) for c in (0, 1)])


CONTACT_SMOOTH = 3  # frames: the wrists' speed is averaged over this many steps


def contact_frame(xy: np.ndarray) -> int:
    """The frame of a stroke's contact in Penn Action joints (T, 13, 2): the striking
    wrist's speed peak. Penn's own start label is each clip's first frame (an arbitrary
    phase), so a label that means the same for every player is taken from the motion: the
    speed of each wrist (its step from frame to frame, averaged over CONTACT_SMOOTH steps),
    the striking wrist the one whose peak is higher, contact the frame at that peak (the
    step ending there). Missing entries ((0, 0) or not finite) are interpolated over time
    first. Checked by eye on stick figures of five forehands (1985, 1991, 2000, 2030,
    2060): the peak falls where the striking arm sweeps forward across the body."""
    xy = np.array(xy, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[1:] != (13, 2) or len(xy) < 2:
        raise ValueError(f"Penn Action joints must have shape (T >= 2, 13, 2), got {xy.shape}")
    xy[np.all(xy == 0, axis=2)] = np.nan
    best, frame = -np.inf, 0
    for j in (PENN_JOINTS.index("l_wrist"), PENN_JOINTS.index("r_wrist")):
        track = _fill_gaps(xy[:, j])
        if not np.isfinite(track).all():
            continue
        step = np.hypot(*np.diff(track, axis=0).T)
        speed = np.convolve(step, np.ones(CONTACT_SMOOTH) / CONTACT_SMOOTH, mode="same")
        k = int(np.argmax(speed))
        if speed[k] > best:
            best, frame = float(speed[k]), k + 1
    return frame


TOP_BAND = 0.05  # x the person's height: the hands this near their highest are at the top


def golf_frames(xy: np.ndarray) -> tuple[int, int]:
    """(top, impact) of a golf swing in Penn Action joints (T, 13, 2), from the hands (the
    mean of both wrists: a golfer's hands grip the club together). The wrists' speed peak
    (``contact_frame``) falls near the impact; before it, the top of the backswing is where
    the downswing starts: the last frame whose hands are within TOP_BAND x the person's
    height (the joints' median vertical extent) of their highest (the hands rest at the
    top for a few frames, and the label the golf swings' phases use is the downswing's
    start); the impact is the hands' lowest frame from the top to 6 frames after the speed
    peak. Missing entries ((0, 0) or not finite) are interpolated over time first. Checked
    on the hands' heights of all 166 swings (the downswing lasts 0-11 frames at 30 fps,
    median 6; the impact falls from 8 frames before the speed peak to 5 after it) and by
    eye on the render of 789 at 25 fps (the hands rest at the top until frame 44, labelled
    42; the club passes the ball between 46 and 48, labelled 47)."""
    xy = np.array(xy, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[1:] != (13, 2) or len(xy) < 2:
        raise ValueError(f"Penn Action joints must have shape (T >= 2, 13, 2), got {xy.shape}")
    peak = contact_frame(xy)
    xy[np.all(xy == 0, axis=2)] = np.nan
    hands = 0.5 * (_fill_gaps(xy[:, PENN_JOINTS.index("l_wrist")])
                   + _fill_gaps(xy[:, PENN_JOINTS.index("r_wrist")]))[:, 1]
    if not np.isfinite(hands).all():
        raise ValueError("a golf swing needs both wrists on some frame")
    person = float(np.nanmedian(np.nanmax(xy[..., 1], axis=1) - np.nanmin(xy[..., 1], axis=1)))
    before = hands[:max(peak, 1)]
    top = int(np.flatnonzero(before <= before.min() + TOP_BAND * person).max())
    end = min(peak + 6, len(hands))
    impact = top + int(np.argmax(hands[top:end]))
    return top, impact


def retarget_penn(xy: np.ndarray, *, height: float = 200.0, centre=(240.0, 160.0),
                  fps_in: float = PENN_FPS, hold: float = 0.6, label: str = "forehand_start"):
    """Penn Action joints (T, 13, 2) onto the renderer's skeleton, resampled to 25 fps.

    Bone directions and foreshortening (length relative to the bone's longest appearance)
    come from the labels; bone lengths from the renderer's body. Entries that are not finite
    or are (0, 0) are treated as missing and interpolated over time; a joint missing in
    every frame stays NaN (absent). ``hold`` s of the first and last pose pad the stroke.
    ``label`` names the stroke's first frame; a tennis stroke's contact is labelled too
    ("forehand_contact", ``contact_frame``); "swing_start" (a golf swing) labels the top of
    the backswing and the impact instead ("swing_top", "swing_impact", ``golf_frames``) and
    puts a club in the hands.
    """
    xy = np.array(xy, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[1:] != (13, 2):
        raise ValueError(f"Penn Action joints must have shape (T, 13, 2), got {xy.shape}")
    xy[np.all(xy == 0, axis=2)] = np.nan
    xy = np.stack([_fill_gaps(xy[:, j]) for j in range(13)], axis=1)
    # the stroke's contact (``contact_frame``), on the gaps filled here, before resampling
    golf = label == "swing_start"
    hit = contact_frame(xy) if len(xy) >= 2 and label.endswith("_start") and not golf else None
    swing = golf_frames(xy) if golf and len(xy) >= 2 else None
    t_in = np.arange(len(xy)) / fps_in
    t_out = np.arange(0.0, t_in[-1] + 1e-9, 1.0 / FPS)
    xy = np.stack([[np.interp(t_out, t_in, xy[:, j, c]) for c in (0, 1)] for j in range(13)])
    xy = xy.transpose(2, 0, 1)  # (T', 13, 2)
    src = {name: xy[:, i] for i, name in enumerate(PENN_JOINTS)}
    src["neck"] = 0.5 * (src["l_shoulder"] + src["r_shoulder"])
    src["pelvis"] = 0.5 * (src["l_hip"] + src["r_hip"])
    torso = np.linalg.norm(src["neck"] - src["pelvis"], axis=1)
    scale = height * TORSO / max(float(np.nanpercentile(torso, 90)), 1e-6)
    pelvis = src["pelvis"] * scale
    pelvis = pelvis - np.nanmean(pelvis, axis=0) + centre
    out = np.full((len(xy), len(SKELETON.joints), 2), np.nan)
    out[:, J["neck"]] = pelvis + _bone(src["pelvis"], src["neck"], TORSO * height)
    for side, hw in (("shoulder", SHOULDER), ("hip", HIP)):
        base = out[:, J["neck"]] if side == "shoulder" else pelvis
        half = 0.5 * _bone(src[f"r_{side}"], src[f"l_{side}"], 2 * hw * height)
        out[:, J[f"r_{side}"]] = base - half
        out[:, J[f"l_{side}"]] = base + half
    for parent, child, length in _BONES:
        out[:, J[child]] = out[:, J[parent]] + _bone(src[parent], src[child], length * height)
    n_hold = int(round(hold * FPS))
    out = np.concatenate([np.repeat(out[:1], n_hold, 0), out, np.repeat(out[-1:], n_hold, 0)])
    events = ((n_hold, label),)

    def at_25(frame):
        return n_hold + min(int(round(frame / fps_in * FPS)), len(t_out) - 1)

    if swing is not None:
        events += ((at_25(swing[0]), "swing_top"), (at_25(swing[1]), "swing_impact"))
    if hit is not None:
        events += ((at_25(hit), label[: -len("_start")] + "_contact"),)
    return Motion(out, events, "club" if golf else "racket")


def join_motions(motions: list[Motion], blend: int = 10) -> Motion:
    """Motions one after the other, each last pose moving to the next first pose linearly over
    ``blend`` frames (a joint absent in either pose stays absent there); events moved."""
    if not motions:
        raise ValueError("join_motions needs at least one motion")
    if blend < 0:
        raise ValueError(f"blend must be >= 0 frames, got {blend}")
    parts, events, start = [], [], 0
    for i, m in enumerate(motions):
        if i:
            prev = parts[-1][-1]
            w = (np.arange(1, blend + 1) / (blend + 1))[:, None, None]
            bridge = (1 - w) * prev[None] + w * m.joints[:1]
            parts.append(bridge)
            start += blend
        events.extend((start + f, label) for f, label in m.events)
        parts.append(m.joints)
        start += len(m.joints)
    implements = {m.implement for m in motions}
    if len(implements) > 1:
        raise ValueError(f"motions with different implements ({sorted(implements)}) cannot be "
                         "joined: a rendered person holds one thing")
    return Motion(np.concatenate(parts), tuple(events), implements.pop())


def _bone(a: np.ndarray, b: np.ndarray, length: float) -> np.ndarray:
    """Vectors a -> b rescaled to ``length`` x their foreshortening (T, 2)."""
    v = b - a
    norm = np.linalg.norm(v, axis=1)
    ref = np.nanpercentile(norm, 95) if np.isfinite(norm).any() else np.nan
    shrink = np.clip(norm / max(ref, 1e-6), 0.3, 1.0)
    unit = v / np.maximum(norm, 1e-9)[:, None]
    return unit * (length * shrink)[:, None]
