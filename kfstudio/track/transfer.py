"""Joint transfer: P_k(t) = P_k^R + v_k(t), v_k robust over the joint's support points.

The displacement is the component-wise median of the support points' correspondence
displacements: with at most half of them wrong it is still right (breakdown 50%), it needs
no scale parameter (Huber does) and no iterations (RANSAC does), and for a pure
translation of a dozen points it is as good as either.
"""

from __future__ import annotations

import numpy as np

from ..model import EdgeSet, Keyframe

INLIER = 0.05  # x the key frame's box height: displacements this close to the median agree


def transfer(keyframe: Keyframe, pairs: np.ndarray, frame_edges: EdgeSet,
             joint_ids) -> np.ndarray:
    """Transferred joints (J, 4): x, y, visible, confidence (0 where not transferred).

    Confidence = share of the joint's support points that have a correspondence agreeing
    with the median displacement. A joint whose support found no correspondence moves with
    the median displacement of all correspondences, at confidence 0.
    """
    if len(pairs) == 0:
        return np.zeros((len(keyframe.joints), 4))
    disp_all = frame_edges.points[pairs[:, 1]] - keyframe.edges.points[pairs[:, 0]]
    return transfer_moves(keyframe, pairs[:, 0], disp_all, joint_ids)


def transfer_moves(keyframe: Keyframe, key_points: np.ndarray, disp_all: np.ndarray,
                   joint_ids) -> np.ndarray:
    """``transfer`` from the correspondences as key-frame point indices (m,) and their
    displacements (m, 2) (frame point - key point): all it needs besides the key frame, so
    a key frame whose joints alone changed is transferred again without matching."""
    out = np.zeros((len(keyframe.joints), 4))
    if len(key_points) == 0:
        return out
    where = _where(keyframe, key_points)
    fallback = np.median(disp_all, axis=0)
    for j in joint_ids:
        x, y, vis = keyframe.joints[j]
        if vis <= 0:
            continue
        idx, v, agree = joint_support(keyframe, j, where, disp_all)
        if len(idx) == 0:
            out[j] = (x + fallback[0], y + fallback[1], 1.0, 0.0)
            continue
        out[j] = (x + v[0], y + v[1], 1.0, agree.sum() / len(keyframe.support[j]))
    return out


def placed(keyframe: Keyframe, box) -> np.ndarray:
    """The key frame's joints (J, 3) moved by the similarity that takes its region of
    interest onto ``box`` (x0, y0, x1, y1): centre onto centre, scaled by the heights.

    Regions are anchored on the torso with one aspect (``keyframes.body_box``), so this is
    the key-frame skeleton at the size and place of the frame's person: where the matcher
    finds no agreement (another person's video) it is a better guess than correspondences
    that do not agree (measured in docs/cross-person.md)."""
    kb = np.asarray(keyframe.box, np.float64)
    b = np.asarray(box, np.float64)
    scale = (b[3] - b[1]) / max(kb[3] - kb[1], 1e-9)
    out = np.array(keyframe.joints, np.float64)
    out[:, :2] = (out[:, :2] - (kb[:2] + kb[2:]) / 2) * scale + (b[:2] + b[2:]) / 2
    return out


def placed_blend(keyframes, box, distances, nearest: int, tau: float) -> np.ndarray:
    """The ``nearest`` key frames the region looks most like (``distances``: their appearance
    distances, inf where none), each ``placed`` on ``box``, averaged joint by joint with
    weights exp(-(d - d_min) / tau) over those that show the joint (J, 3; visibility the
    nearest key frame's). Several people's exemplars of a phase each miss the person in their
    own way; their look-weighted mean misses less (docs/cross-person.md)."""
    return placed_blend_spread(keyframes, box, distances, nearest, tau)[0]


def placed_blend_spread(keyframes, box, distances, nearest: int,
                        tau: float) -> tuple[np.ndarray, np.ndarray]:
    """``placed_blend``'s joints (J, 3) and how far the exemplars lie from them (J,) px: per
    joint the weighted root mean square distance of the placed key frames that show it from
    their mean (0 where one shows it, NaN where none does). Where the exemplars disagree on a
    joint, their mean is a guess, and the track should say so."""
    d = np.asarray(distances, np.float64)
    order = [int(i) for i in np.argsort(np.where(np.isfinite(d), d, np.inf))[:max(nearest, 1)]
             if np.isfinite(d[i])]
    if not order:
        raise ValueError("placed_blend needs at least one key frame with a finite distance")
    out = placed(keyframes[order[0]], box)
    weight = np.exp(-(d[order] - d[order[0]]) / tau)
    each = np.stack([out] + [placed(keyframes[i], box) for i in order[1:]])  # (m, J, 3)
    w = weight[:, None] * (each[:, :, 2] > 0)  # (m, J)
    mass = w.sum(axis=0)
    some = mass > 0
    mean = (w[:, :, None] * each[:, :, :2]).sum(axis=0) / np.where(some, mass, 1.0)[:, None]
    out[some, :2] = mean[some]
    sq = (w * ((each[:, :, :2] - mean[None]) ** 2).sum(axis=2)).sum(axis=0)
    spread = np.where(some, np.sqrt(sq / np.where(some, mass, 1.0)), np.nan)
    return out, spread


def pair_of_point(keyframe: Keyframe, pairs: np.ndarray) -> np.ndarray:
    """(n,) index into ``pairs`` of each key-frame edge point's correspondence, -1 if none."""
    return _where(keyframe, pairs[:, 0])


def _where(keyframe: Keyframe, key_points: np.ndarray) -> np.ndarray:
    where = np.full(len(keyframe.edges), -1, np.int64)
    where[key_points] = np.arange(len(key_points))
    return where


def joint_support(keyframe: Keyframe, j: int, where: np.ndarray, disp_all: np.ndarray):
    """Joint j's support points that have a correspondence: (their indices into the pairs,
    the median displacement (2,) or None, whether each agrees with it within INLIER x the
    key frame's box height)."""
    sup = keyframe.support[j]
    idx = where[sup] if len(sup) else np.zeros(0, np.int64)
    idx = idx[idx >= 0]
    if len(idx) == 0:
        return idx, None, np.zeros(0, bool)
    disp = disp_all[idx]
    v = np.median(disp, axis=0)
    tol = INLIER * (keyframe.box[3] - keyframe.box[1])
    return idx, v, np.hypot(*(disp - v).T) <= tol
