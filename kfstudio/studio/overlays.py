"""What the overlays on the frame look like: colours by provenance and confidence, joint
markers, the correspondence field of one joint, the legend. Plain data in, arrays out, so
the drawing is tested without a browser.

Colours are picked to stay apart from each other and from skin, clothing and court colours:
key frame green, matched yellow (confident) to red (doubtful), corrected cyan-blue,
imported violet; the silhouette magenta; the edge points a small light grey.
"""

from __future__ import annotations

import numpy as np

from ..track.transfer import joint_support, pair_of_point

# the region's outline says where it came from
REGION_COLOURS = {"keyframe": (40, 220, 40), "user": (60, 140, 255), "detected": (255, 160, 0),
                  "tracked": (255, 255, 0), "template": (160, 160, 160), "none": (160, 160, 160)}
PROVENANCE_COLOURS = {"keyframe": (60, 235, 60), "user": (40, 190, 255),
                      "imported": (190, 120, 255), "none": (140, 140, 140),
                      # a key frame's joint copied from the track, not yet placed, moved or
                      # confirmed: drawn as a green ring (``joint_style``)
                      "unconfirmed": (60, 235, 60)}
MATCHED_GOOD = (255, 225, 0)  # confidence 1
MATCHED_DOUBT = (255, 40, 40)  # confidence 0
SILHOUETTE = (255, 0, 230)
EDGES = (215, 215, 215)
EDGE_SIZE = 0.004  # x the frame's width in scene units (about 3 screen px): the person stays
# visible under them
EDGE_STRIDE = 2  # every other edge point
FIELD_AGREE = (60, 235, 60)
FIELD_DISAGREE = (255, 70, 70)
BONE = (250, 250, 250)
DISK_PX = 32
CONFIDENCE_SHADES = 4  # steps between doubtful and confident


def joint_colour(prov: str, confidence: float = 1.0) -> tuple[int, int, int]:
    """The marker colour of a joint: by provenance; a matched joint by its confidence too
    (yellow at 1, through orange, to red at 0, in five shades)."""
    if prov == "matched":
        c = float(np.clip(confidence if np.isfinite(confidence) else 0.0, 0.0, 1.0))
        # five shades: a marker's image is sent again only when its shade changes
        c = round(c * CONFIDENCE_SHADES) / CONFIDENCE_SHADES
        return tuple(int(round(b + (g - b) * c)) for g, b in zip(MATCHED_GOOD, MATCHED_DOUBT,
                                                                   strict=True))
    return PROVENANCE_COLOURS.get(prov, PROVENANCE_COLOURS["none"])


def joint_style(prov: str, confidence: float = 1.0) -> tuple[tuple[int, int, int], bool]:
    """(colour, hollow) of a joint's marker: a key frame's unconfirmed joint is a ring."""
    return joint_colour(prov, confidence), prov == "unconfirmed"


def disk_image(colour, size: int = DISK_PX, hollow: bool = False) -> np.ndarray:
    """(size, size, 4) uint8 RGBA: a filled disk in ``colour`` with a dark rim, transparent
    outside (a flat, unlit marker that reads on light and dark backgrounds); ``hollow``: a
    ring, transparent inside (a key frame's joint not yet confirmed)."""
    yy, xx = np.mgrid[:size, :size]
    r = np.hypot(xx - (size - 1) / 2, yy - (size - 1) / 2) / (size / 2)
    out = np.zeros((size, size, 4), np.uint8)
    out[r <= 1.0] = (20, 20, 20, 255)
    out[r <= 0.72, :3] = colour
    if hollow:
        out[r <= 0.38] = 0
        out[(r > 0.38) & (r <= 0.46)] = (20, 20, 20, 255)
    return out


def thinned(points: np.ndarray, stride: int = EDGE_STRIDE) -> np.ndarray:
    return np.asarray(points)[::stride]


def field_pairs(keyframe, pairs: np.ndarray, frame_points: np.ndarray, joint: int):
    """The correspondences that move ``joint``: its support points' matches, as (k, 2, 2)
    segments (key-frame point -> frame point, both in frame pixels) and (k,) whether each
    agrees with the joint's displacement (``transfer``'s inlier test).

    Drawing only these (not every pair) makes the field readable: the agreeing segments are
    a bundle of parallel arrows of the joint's displacement, and the red ones are what
    pulled it off."""
    empty = np.zeros((0, 2, 2)), np.zeros(0, bool)
    if len(pairs) == 0 or joint >= len(keyframe.support) or keyframe.joints[joint, 2] <= 0:
        return empty
    a_all = keyframe.edges.points[pairs[:, 0]]
    b_all = frame_points[pairs[:, 1]]
    idx, _, agree = joint_support(keyframe, joint, pair_of_point(keyframe, pairs),
                                  b_all - a_all)
    if len(idx) == 0:
        return empty
    return np.stack([a_all[idx], b_all[idx]], axis=1), agree


def with_arrowheads(segments: np.ndarray, agree: np.ndarray, head: float = 0.3,
                    angle: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
    """Segments (k, 2, 2) a -> b with two short strokes at each b (an arrowhead, ``head`` x
    the segment's length, ``angle`` rad off its direction), and ``agree`` repeated for them:
    (3k, 2, 2), (3k,). A segment of zero length gets no head."""
    seg = np.asarray(segments, np.float64).reshape(-1, 2, 2)
    if len(seg) == 0:
        return seg, np.asarray(agree, bool)
    a, b = seg[:, 0], seg[:, 1]
    back = (a - b) * head
    heads = []
    for sign in (1.0, -1.0):
        c, s_ = np.cos(sign * angle), np.sin(sign * angle)
        rot = np.column_stack([c * back[:, 0] - s_ * back[:, 1],
                               s_ * back[:, 0] + c * back[:, 1]])
        heads.append(np.stack([b, b + rot], axis=1))
    out = np.concatenate([seg, *heads])
    return out, np.concatenate([np.asarray(agree, bool)] * 3)


def _swatch(colour, shape: str = "dot") -> str:
    r, g, b = colour
    if shape == "line":
        return (f'<span style="display:inline-block;width:16px;height:3px;background:'
                f'rgb({r},{g},{b});vertical-align:middle;margin-right:4px"></span>')
    if shape == "ring":
        return (f'<span style="display:inline-block;width:6px;height:6px;border-radius:50%;'
                f'border:3px solid rgb({r},{g},{b});outline:1px solid #222;'
                f'vertical-align:middle;margin-right:4px"></span>')
    return (f'<span style="display:inline-block;width:10px;height:10px;border-radius:50%;'
            f'background:rgb({r},{g},{b});border:1px solid #222;vertical-align:middle;'
            f'margin-right:4px"></span>')


def legend_html(region_colours: dict = REGION_COLOURS) -> str:
    """The overlays' legend for the panel (HTML)."""
    items = [
        (_swatch(PROVENANCE_COLOURS["keyframe"]), "key frame"),
        (_swatch(PROVENANCE_COLOURS["unconfirmed"], "ring"),
         "key frame, copied from the track: not confirmed yet"),
        (_swatch(MATCHED_GOOD), "matched, confident"),
        (_swatch(MATCHED_DOUBT), "matched, doubtful"),
        (_swatch(PROVENANCE_COLOURS["user"]), "corrected by you"),
        (_swatch(PROVENANCE_COLOURS["imported"]), "imported"),
        (_swatch(SILHOUETTE, "line"), "silhouette"),
        (_swatch(EDGES), "edge points"),
        (_swatch(FIELD_AGREE, "line") + _swatch(FIELD_DISAGREE, "line"),
         "joint's correspondences (agree / not)"),
    ]
    region = " ".join(f'{_swatch(c, "line")}{name}' for name, c in region_colours.items()
                      if name not in ("none", "template"))
    rows = "".join(f'<div style="white-space:nowrap">{s}{t}</div>' for s, t in items)
    return (f'<div style="font-size:12px;line-height:1.5">{rows}'
            f'<div style="margin-top:4px">region: {region}</div></div>')
