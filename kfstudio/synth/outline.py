"""Articulated outline shapes with correspondences known by construction.

A figure is a set of capsules (limbs); each outline point is fixed in its limb's frame, so
the same point can be found in any pose. Points hidden inside another limb are dropped.
Used by the matcher tests and benchmarks.
"""

from __future__ import annotations

import numpy as np

from ..model import EdgeSet

# limb: (parent joint, child joint, radius px) for a figure about 200 px tall
JOINTS = ("pelvis", "neck", "head", "l_elbow", "l_wrist", "r_elbow", "r_wrist",
          "l_knee", "l_ankle", "r_knee", "r_ankle")
LIMBS = (
    ("pelvis", "neck", 17.0), ("neck", "head", 13.0),
    ("neck", "l_elbow", 6.0), ("l_elbow", "l_wrist", 5.0),
    ("neck", "r_elbow", 6.0), ("r_elbow", "r_wrist", 5.0),
    ("pelvis", "l_knee", 8.0), ("l_knee", "l_ankle", 6.5),
    ("pelvis", "r_knee", 8.0), ("r_knee", "r_ankle", 6.5),
)
LENGTHS = (62.0, 24.0, 30.0, 28.0, 30.0, 28.0, 46.0, 44.0, 46.0, 44.0)
REST_ANGLES = (-90.0, -90.0, 110.0, 100.0, 70.0, 80.0, 100.0, 95.0, 80.0, 85.0)  # degrees


def joint_positions(angles_deg, origin=(100.0, 120.0)) -> dict[str, np.ndarray]:
    """Joint coordinates for absolute limb angles (degrees, y down)."""
    pos = {"pelvis": np.asarray(origin, dtype=np.float64)}
    for (a, b, _), length, ang in zip(LIMBS, LENGTHS, angles_deg, strict=True):
        t = np.deg2rad(ang)
        pos[b] = pos[a] + length * np.array([np.cos(t), np.sin(t)])
    return pos


def _capsule_outline(length: float, radius: float, spacing: float):
    """Outline samples in limb coordinates (u along, v across) and their tangent angles."""
    side = np.arange(0.0, length, spacing)
    arc = np.arange(0.0, np.pi, spacing / radius)
    u = np.concatenate([side, length + radius * np.sin(arc), side[::-1],
                        -radius * np.sin(arc)])
    v = np.concatenate([np.full(len(side), radius), radius * np.cos(arc),
                        np.full(len(side), -radius), -radius * np.cos(arc)])
    tangent = np.concatenate([np.zeros(len(side)), np.pi / 2 + arc, np.zeros(len(side)),
                              np.pi / 2 + arc])
    return np.column_stack([u, v]), tangent


def outline(angles_deg, *, spacing: float = 6.0, origin=(100.0, 120.0)):
    """All outline points of a pose with their identity.

    Returns:
        (points (n, 2), tangent angles (n,), ids (n,) int64): ids are stable across poses.
    """
    pos = joint_positions(angles_deg, origin)
    pts, angs, ids, segs = [], [], [], []
    next_id = 0
    for (a, b, radius), length in zip(LIMBS, LENGTHS, strict=True):
        uv, tan = _capsule_outline(length, radius, spacing)
        d = (pos[b] - pos[a]) / length
        nrm = np.array([-d[1], d[0]])
        pts.append(pos[a] + uv[:, :1] * d + uv[:, 1:] * nrm)
        angs.append(np.mod(np.arctan2(d[1], d[0]) + tan, np.pi))
        ids.append(next_id + np.arange(len(uv)))
        next_id += len(uv)
        segs.append((pos[a], pos[b], radius))
    p, ang, ident = np.concatenate(pts), np.concatenate(angs), np.concatenate(ids)
    limb_of = np.concatenate([np.full(len(x), k) for k, x in enumerate(pts)])
    visible = np.ones(len(p), dtype=bool)
    for k, (s0, s1, radius) in enumerate(segs):
        seg = s1 - s0
        t = np.clip((p - s0) @ seg / (seg @ seg), 0.0, 1.0)
        dist = np.hypot(*(p - (s0 + t[:, None] * seg)).T)
        visible &= (limb_of == k) | (dist > radius - 0.5)
    return p[visible], ang[visible], ident[visible]


def pose_pair(rng: np.random.Generator, change_deg: float, *, clutter: int = 0,
              noise_px: float = 0.0, spacing: float = 6.0):
    """Two poses of the figure and their true correspondences.

    Args:
        change_deg: standard deviation of the limb angle change between the poses.
        clutter: number of random edge points added to the second shape.
        noise_px: position noise on the second shape.

    Returns:
        (a: EdgeSet, b: EdgeSet, truth: (k, 2) int64 index pairs of the same outline point).
    """
    rest = np.asarray(REST_ANGLES) + rng.normal(0, 10, len(REST_ANGLES))
    moved = rest + rng.normal(0, change_deg, len(REST_ANGLES))
    pa, aa, ia = outline(rest, spacing=spacing)
    pb, ab, ib = outline(moved, spacing=spacing, origin=(100.0 + rng.normal(0, 5), 120.0))
    pb = pb + rng.normal(0, noise_px, pb.shape) if noise_px else pb
    if clutter:
        lo, hi = pb.min(axis=0) - 20, pb.max(axis=0) + 20
        pb = np.vstack([pb, rng.uniform(lo, hi, (clutter, 2))])
        ab = np.concatenate([ab, rng.uniform(0, np.pi, clutter)])
    _, xa, xb = np.intersect1d(ia, ib, return_indices=True)
    return EdgeSet(pa, aa), EdgeSet(pb, ab), np.column_stack([xa, xb]).astype(np.int64)


def correspondence_accuracy(pairs: np.ndarray, truth: np.ndarray, b: EdgeSet,
                            tolerance: float = 8.0) -> float:
    """Share of truly corresponding points of A matched within ``tolerance`` px of the truth."""
    if len(truth) == 0:
        return 0.0
    found = dict(zip(pairs[:, 0].tolist(), pairs[:, 1].tolist(), strict=True))
    hits = 0
    for ia, ib in truth:
        jb = found.get(int(ia))
        if jb is not None and np.hypot(*(b.points[jb] - b.points[ib])) <= tolerance:
            hits += 1
    return hits / len(truth)
