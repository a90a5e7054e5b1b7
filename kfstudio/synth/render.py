"""Draw an articulated person on a tennis court, with exact joints, boxes and silhouettes."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from .motion import SKELETON, Motion

# limbs back to front: (name, joint a, joint b, width / height, colour key)
LIMBS = (
    ("r_thigh", "r_hip", "r_knee", 0.075, "shorts"),
    ("l_thigh", "l_hip", "l_knee", 0.075, "shorts"),
    ("r_shin", "r_knee", "r_ankle", 0.055, "skin"), ("l_shin", "l_knee", "l_ankle", 0.055, "skin"),
    ("neck", "neck", "head", 0.045, "skin"),
    ("l_upper", "l_shoulder", "l_elbow", 0.055, "shirt"),
    ("l_fore", "l_elbow", "l_wrist", 0.045, "skin"),
    ("r_upper", "r_shoulder", "r_elbow", 0.055, "shirt"),
    ("r_fore", "r_elbow", "r_wrist", 0.045, "skin"),
)
# torso, head, hands and feet are drawn with their own shapes; ids below index PARTS
PARTS = ("background", "torso", "head", "r_hand", "l_hand", "r_foot", "l_foot", "racket") + tuple(
    name for name, *_ in LIMBS) + ("club",)
PART_ID = {name: i for i, name in enumerate(PARTS)}
# the parts a joint lies on: a joint covered by any other part is occluded
JOINT_PARTS = {
    "head": ("head", "neck"), "neck": ("neck", "torso", "head"),
    "r_shoulder": ("torso", "r_upper"), "l_shoulder": ("torso", "l_upper"),
    "r_elbow": ("r_upper", "r_fore"), "l_elbow": ("l_upper", "l_fore"),
    "r_wrist": ("r_fore", "r_hand", "racket", "club"), "l_wrist": ("l_fore", "l_hand", "club"),
    "r_hip": ("torso", "r_thigh"), "l_hip": ("torso", "l_thigh"),
    "r_knee": ("r_thigh", "r_shin"), "l_knee": ("l_thigh", "l_shin"),
    "r_ankle": ("r_shin", "r_foot"), "l_ankle": ("l_shin", "l_foot"),
}
SKIN = ((90, 140, 200), (60, 105, 160), (140, 180, 225), (45, 75, 115))
SHIRT = ((200, 70, 40), (40, 40, 200), (230, 230, 230), (40, 160, 240), (60, 60, 60))
SHORTS = ((40, 40, 40), (230, 230, 230), (120, 60, 20), (30, 30, 110))


@dataclass(frozen=True)
class Look:
    """Clothing colours (BGR) of one player."""

    skin: tuple[int, int, int]
    shirt: tuple[int, int, int]
    shorts: tuple[int, int, int]
    shoes: tuple[int, int, int] = (245, 245, 245)

    @staticmethod
    def random(rng: np.random.Generator) -> Look:
        pick = lambda palette: tuple(int(c) for c in palette[rng.integers(len(palette))])  # noqa: E731
        return Look(pick(SKIN), pick(SHIRT), pick(SHORTS))


def _shade(colour, factor):
    return tuple(int(np.clip(c * factor, 0, 255)) for c in colour)


def _pt(p) -> tuple[int, int]:
    return int(round(p[0] * 16)), int(round(p[1] * 16))  # 4 fractional bits


def _capsule(img, ids, a, b, width, colour, part):
    w = max(int(round(width)), 1)
    d = np.asarray(b, float) - a
    nrm = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-9)
    cv2.line(img, _pt(a), _pt(b), colour, w, cv2.LINE_AA, 4)
    # light from the top left: a highlight stripe on one side, a shadow on the other
    side = -1.0 if nrm[1] > 0 else 1.0
    off = side * nrm * width * 0.2
    cv2.line(img, _pt(a + off), _pt(b + off), _shade(colour, 1.18), max(w // 3, 1), cv2.LINE_AA, 4)
    cv2.line(img, _pt(a - 1.6 * off), _pt(b - 1.6 * off), _shade(colour, 0.7), max(w // 5, 1),
             cv2.LINE_AA, 4)
    cv2.line(ids, _pt(a), _pt(b), part, w, cv2.LINE_8, 4)


def draw_person(img, ids, joints: np.ndarray, look: Look, height: float,
                implement: str = "racket") -> None:
    """Draw one person (joints (14, 2) px; NaN joints are absent and not drawn) holding
    ``implement`` (``motion.IMPLEMENTS``)."""
    p = {name: joints[i] for i, name in enumerate(SKELETON.joints)}
    ok = {name: bool(np.all(np.isfinite(v))) for name, v in p.items()}
    colours = {"skin": look.skin, "shirt": look.shirt, "shorts": look.shorts}
    for name, a, b, width, key in LIMBS[:4]:
        if ok[a] and ok[b]:
            _capsule(img, ids, p[a], p[b], width * height, colours[key], PART_ID[name])
    for side, sign in (("r", -1.0), ("l", 1.0)):
        if ok[f"{side}_ankle"]:
            toe = p[f"{side}_ankle"] + height * np.array([0.06 * sign, 0.012])
            _capsule(img, ids, p[f"{side}_ankle"], toe, 0.035 * height, look.shoes,
                     PART_ID[f"{side}_foot"])
    torso = [p[n] for n in ("r_shoulder", "l_shoulder", "l_hip", "r_hip") if ok[n]]
    if len(torso) == 4:
        poly = np.array(torso)
        centre = poly.mean(axis=0)
        poly = centre + 1.12 * (poly - centre)
        pts = np.round(poly * 16).astype(np.int32)
        cv2.fillPoly(img, [pts], look.shirt, cv2.LINE_AA, 4)
        cv2.fillPoly(ids, [pts], PART_ID["torso"], cv2.LINE_8, 4)
        cv2.line(img, _pt(0.5 * (poly[0] + poly[3])), _pt(0.5 * (poly[1] + poly[2])),
                 _shade(look.shirt, 0.85), max(int(0.02 * height), 1), cv2.LINE_AA, 4)
    for name, a, b, width, key in LIMBS[4:]:
        if ok[a] and ok[b]:
            _capsule(img, ids, p[a], p[b], width * height, colours[key], PART_ID[name])
    if ok["head"]:
        r = int(round(0.065 * height * 16))
        cv2.circle(img, _pt(p["head"]), r, look.skin, -1, cv2.LINE_AA, 4)
        cv2.circle(img, _pt(p["head"] + [0, -0.03 * height]), int(r * 0.8),
                   _shade(look.skin, 0.45), -1, cv2.LINE_AA, 4)  # hair
        cv2.circle(ids, _pt(p["head"]), r, PART_ID["head"], -1, cv2.LINE_8, 4)
    hands, dirs = [], []
    for side in ("r", "l"):
        w, e = f"{side}_wrist", f"{side}_elbow"
        if ok[w] and ok[e]:
            d = (p[w] - p[e]) / max(np.hypot(*(p[w] - p[e])), 1e-9)
            hand = p[w] + d * 0.035 * height
            hands.append(hand)
            dirs.append(d)
            cv2.circle(img, _pt(hand), int(0.028 * height * 16), look.skin, -1, cv2.LINE_AA, 4)
            cv2.circle(ids, _pt(hand), int(0.028 * height * 16), PART_ID[f"{side}_hand"], -1,
                       cv2.LINE_8, 4)
            if implement == "racket" and side == "r":
                _racket(img, ids, hand, d, height)
    if implement == "club" and hands:
        _club(img, ids, np.mean(hands, axis=0), np.sum(dirs, axis=0), height)


def _racket(img, ids, hand, forearm_dir, height):
    ang = np.arctan2(forearm_dir[1], forearm_dir[0]) + np.deg2rad(15)
    d = np.array([np.cos(ang), np.sin(ang)])
    neck = hand + d * 0.10 * height
    centre = neck + d * 0.075 * height
    axes = (int(0.075 * height * 16), int(0.05 * height * 16))
    cv2.line(img, _pt(hand), _pt(neck), (30, 30, 30), max(int(0.015 * height), 1), cv2.LINE_AA, 4)
    cv2.line(ids, _pt(hand), _pt(neck), PART_ID["racket"], max(int(0.015 * height), 1),
             cv2.LINE_8, 4)
    deg = float(np.rad2deg(ang))
    cv2.ellipse(img, _pt(centre), axes, deg, 0, 360, (200, 200, 200), -1, cv2.LINE_AA, 4)
    cv2.ellipse(img, _pt(centre), axes, deg, 0, 360, (20, 20, 160), max(int(0.012 * height), 1),
                cv2.LINE_AA, 4)
    cv2.ellipse(ids, _pt(centre), axes, deg, 0, 360, PART_ID["racket"], -1, cv2.LINE_8, 4)


CLUB_LENGTH = 0.5  # x the person's height: an iron's shaft and head


def _club(img, ids, grip, direction, height):
    """A golf club held in both hands: the shaft from the hands' mean along the forearms'
    mean direction, a small head at its end."""
    norm = float(np.hypot(*direction))
    if not norm > 1e-9:  # the forearms point apart: no direction to hold the club in
        return
    end = grip + direction / norm * CLUB_LENGTH * height
    width = max(int(0.012 * height), 1)
    cv2.line(img, _pt(grip), _pt(end), (40, 40, 40), width, cv2.LINE_AA, 4)
    cv2.line(ids, _pt(grip), _pt(end), PART_ID["club"], width, cv2.LINE_8, 4)
    r = int(0.025 * height * 16)
    cv2.circle(img, _pt(end), r, (170, 170, 175), -1, cv2.LINE_AA, 4)
    cv2.circle(ids, _pt(end), r, PART_ID["club"], -1, cv2.LINE_8, 4)


def course_background(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A golf course seen down the line: sky, a tree line, a mown fairway with stripes, a
    bag and a few markers."""
    img = np.zeros((height, width, 3), np.uint8)
    horizon = int(rng.uniform(0.3, 0.4) * height)
    for y in range(horizon):  # sky, lighter towards the horizon
        u = y / max(horizon - 1, 1)
        img[y] = (int(235 - 40 * (1 - u)), int(200 - 20 * (1 - u)), int(150 + 50 * u))
    x = 0
    while x < width:  # the tree line: overlapping crowns of several greens
        r = int(rng.integers(12, 30))
        green = (int(rng.integers(30, 60)), int(rng.integers(80, 120)), int(rng.integers(30, 60)))
        cv2.circle(img, (x, horizon - int(rng.integers(0, r))), r, green, -1, cv2.LINE_AA)
        x += int(rng.integers(8, 20))
    img[horizon:] = (60, 150, 70)
    stripe = int(rng.integers(20, 40))
    for y in range(horizon, height, 2 * stripe):  # mowing stripes
        cv2.rectangle(img, (0, y), (width, min(y + stripe, height)), (70, 165, 85), -1)
    for _ in range(int(rng.integers(3, 7))):  # a bag, tee markers, a rake
        x, y = int(rng.integers(0, width)), int(rng.integers(horizon + 10, height))
        colour = tuple(int(c) for c in rng.integers(20, 255, 3))
        kind = rng.integers(3)
        if kind == 0:
            cv2.rectangle(img, (x, y - 40), (x + 16, y), colour, -1)
        elif kind == 1:
            cv2.circle(img, (x, y), int(rng.integers(4, 8)), colour, -1, cv2.LINE_AA)
        else:
            cv2.line(img, (x, y), (x + int(rng.integers(30, 60)), y - 10), colour, 2,
                     cv2.LINE_AA)
    return img


def court_background(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A hard court seen from behind the baseline, with lines, a net, a fence and clutter."""
    img = np.zeros((height, width, 3), np.uint8)
    img[:] = (150, 100, 60)  # blue court
    horizon = int(0.28 * height)
    img[:horizon] = (70, 110, 70)  # fence and trees
    for x in range(0, width, int(rng.integers(18, 30))):
        cv2.line(img, (x, 0), (x, horizon), (60, 96, 60), 2)
    for y in range(6, horizon, 12):
        cv2.line(img, (0, y), (width, y), (76, 118, 76), 1)
    net = int(0.36 * height)
    cv2.rectangle(img, (0, horizon), (width, net), (50, 50, 50), -1)
    for x in range(0, width, 6):
        cv2.line(img, (x, horizon), (x, net), (62, 62, 62), 1)  # low-contrast mesh
    cv2.line(img, (0, horizon), (width, horizon), (240, 240, 240), 3)
    white = (235, 235, 235)
    vx = width / 2
    for frac in (-0.42, -0.33, 0.33, 0.42):  # side and singles lines in perspective
        cv2.line(img, (int(vx + frac * width * 0.45), net), (int(vx + frac * width * 1.6), height),
                 white, 2, cv2.LINE_AA)
    cv2.line(img, (int(vx), net), (int(vx), int(0.6 * height)), white, 2, cv2.LINE_AA)
    for y in (int(0.6 * height), int(0.93 * height)):
        cv2.line(img, (0, y), (width, y), white, 3, cv2.LINE_AA)
    for _ in range(int(rng.integers(6, 12))):  # balls, bags, boards
        x, y = int(rng.integers(0, width)), int(rng.integers(net, height))
        kind = rng.integers(3)
        colour = tuple(int(c) for c in rng.integers(20, 255, 3))
        if kind == 0:
            cv2.circle(img, (x, y), int(rng.integers(3, 6)), (60, 230, 220), -1, cv2.LINE_AA)
        elif kind == 1:
            size = (int(rng.integers(20, 50)), int(rng.integers(8, 20)))
            cv2.rectangle(img, (x, y), (x + size[0], y + size[1]), colour, -1)
        else:
            cv2.ellipse(img, (x, y), (int(rng.integers(10, 25)), int(rng.integers(5, 10))), 0, 0,
                        360, colour, -1, cv2.LINE_AA)
    for x in range(0, width, int(rng.integers(60, 110))):  # advertising boards
        colour = tuple(int(c) for c in rng.integers(40, 255, 3))
        cv2.rectangle(img, (x, horizon - 14), (x + 50, horizon - 2), colour, -1)
        cv2.line(img, (x + 6, horizon - 8), (x + 40, horizon - 8), (255, 255, 255), 2)
    return img


@dataclass(frozen=True)
class RenderOptions:
    """How a sequence is filmed: size, camera motion, sensor noise, compression."""

    width: int = 480
    height: int = 360
    pan_px: float = 30.0  # amplitude of a slow horizontal camera pan
    pan_period_s: float = 40.0
    jitter_px: float = 0.5  # per-frame camera shake, standard deviation
    noise: float = 3.0  # Gaussian sensor noise, grey levels
    jpeg_quality: int = 85  # per-frame compression before the video codec; 0 = none
    person_height: float = 200.0


@dataclass(frozen=True)
class RenderedFrame:
    image: np.ndarray  # (H, W, 3) uint8 BGR
    joints: np.ndarray  # (14, 3) float64: x, y, v (2 visible, 1 occluded, 0 absent)
    box: tuple[float, float, float, float]  # person box x0, y0, x1, y1 (px); zeros if unseen
    mask: np.ndarray  # (H, W) bool silhouette (person and what the hands hold)


def render_sequence(motion: Motion, options: RenderOptions, seed: int) -> Iterator[RenderedFrame]:
    """Render every frame of ``motion``; deterministic for a seed."""
    joints_all = np.asarray(motion.joints, dtype=np.float64)
    if joints_all.ndim != 3 or joints_all.shape[1:] != (len(SKELETON.joints), 2):
        raise ValueError(f"joint trajectories must have shape (T, {len(SKELETON.joints)}, 2), "
                         f"got {joints_all.shape}")
    rng = np.random.default_rng(seed)
    look = Look.random(rng)
    margin = int(np.ceil(options.pan_px + 4 * options.jitter_px + 4))
    world_w = options.width + 2 * margin
    scene = course_background if motion.implement == "club" else court_background
    background = scene(rng, world_w, options.height)
    fps = 25.0
    for f, joints in enumerate(joints_all):
        pan = options.pan_px * np.sin(2 * np.pi * f / fps / options.pan_period_s)
        shake = rng.normal(0, options.jitter_px, 2) if options.jitter_px else np.zeros(2)
        world = background.copy()
        ids = np.zeros(world.shape[:2], np.uint8)
        draw_person(world, ids, joints + [margin, 0], look, options.person_height,
                    motion.implement)
        shift = np.array([margin + pan + shake[0], shake[1]])
        affine = np.array([[1, 0, -shift[0]], [0, 1, -shift[1]]], dtype=np.float64)
        size = (options.width, options.height)
        image = cv2.warpAffine(world, affine, size, flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REFLECT)
        part = cv2.warpAffine(ids, affine, size, flags=cv2.INTER_NEAREST)
        image = _sensor(image, rng, options)
        img_joints = joints + [margin, 0] - shift
        yield RenderedFrame(image, _visibility(img_joints, part), _box(part > 0), part > 0)


def _sensor(image, rng, options):
    if options.noise:
        noisy = image.astype(np.int16) + rng.normal(0, options.noise, image.shape).astype(np.int16)
        image = np.clip(noisy, 0, 255).astype(np.uint8)
    if options.jpeg_quality:
        _, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, options.jpeg_quality])
        image = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return image


def _visibility(joints: np.ndarray, part: np.ndarray) -> np.ndarray:
    h, w = part.shape
    out = np.zeros((len(joints), 3))
    for i, name in enumerate(SKELETON.joints):
        x, y = joints[i]
        if not (np.isfinite(x) and np.isfinite(y)):
            out[i] = (0.0, 0.0, 0.0)
            continue
        xi, yi = int(round(x)), int(round(y))
        if not (0 <= xi < w and 0 <= yi < h):
            out[i] = (x, y, 0.0)
            continue
        own = {PART_ID[p] for p in JOINT_PARTS[name]}
        out[i] = (x, y, 2.0 if int(part[yi, xi]) in own else 1.0)
    return out


def _box(mask: np.ndarray) -> tuple[float, float, float, float]:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return (0.0, 0.0, 0.0, 0.0)
    return (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))

