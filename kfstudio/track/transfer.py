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
    out = np.zeros((len(keyframe.joints), 4))
    if len(pairs) == 0:
        return out
    disp_all = frame_edges.points[pairs[:, 1]] - keyframe.edges.points[pairs[:, 0]]
    where = np.full(len(keyframe.edges), -1, np.int64)
    where[pairs[:, 0]] = np.arange(len(pairs))
    tol = INLIER * (keyframe.box[3] - keyframe.box[1])
    fallback = np.median(disp_all, axis=0)
    for j in joint_ids:
        x, y, vis = keyframe.joints[j]
        if vis <= 0:
            continue
        sup = keyframe.support[j]
        idx = where[sup] if len(sup) else np.zeros(0, np.int64)
        idx = idx[idx >= 0]
        if len(idx) == 0:
            out[j] = (x + fallback[0], y + fallback[1], 1.0, 0.0)
            continue
        disp = disp_all[idx]
        v = np.median(disp, axis=0)
        agree = np.hypot(*(disp - v).T) <= tol
        out[j] = (x + v[0], y + v[1], 1.0, agree.sum() / len(sup))
    return out
