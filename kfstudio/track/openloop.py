"""Open-loop baseline: transfer joints from the previous frame instead of a key frame.

Frame t-1's edges and estimated joints become a temporary key frame for frame t, so errors
accumulate (the paper's point: the closed loop does not drift). Starts from the key frame
that best matches the first frame.
"""

from __future__ import annotations

import numpy as np

from ..model import Keyframe, Library
from ..shape import OrderStructureMatcher
from .keyframes import SUPPORT_RADIUS, half_joints, support_points
from .pipeline import PreparedLibrary, frame_edges
from .transfer import transfer


def open_loop(frames, boxes: np.ndarray, library: Library, start: np.ndarray,
              options) -> np.ndarray:
    """Joints (N, J, 4) tracked open loop from ``start`` (J, 4) at frame 0."""
    prep = PreparedLibrary(library, options)
    joints = [np.asarray(start, dtype=np.float64)]
    previous = None
    for t, image in enumerate(frames):
        if t == 0:
            previous = image
            continue
        est = joints[-1].copy()
        for half, idx in prep.groups.items():
            ids = half_joints(library.skeleton, half)
            step = prep.steps[half]
            prev_edges = frame_edges(previous, boxes[t - 1], half, step)
            cur_edges = frame_edges(image, boxes[t], half, step)
            if len(prev_edges) < 4 or len(cur_edges) < 4:
                continue
            j3 = np.column_stack([joints[-1][:, :2], (joints[-1][:, 2] > 0).astype(float)])
            b = boxes[t - 1]
            support = support_points(prev_edges, j3, ids, SUPPORT_RADIUS * (b[3] - b[1]))
            temp = Keyframe(f"frame{t - 1}", half, "", t - 1, tuple(b), prev_edges, j3, support,
                            step=step)
            radius = getattr(prep.prepared[idx[0]], "radius", None)
            prepared = (prep.matcher.prepare(prev_edges, radius)
                        if isinstance(prep.matcher, OrderStructureMatcher)
                        else prep.matcher.prepare(prev_edges))
            m = prep.matcher.match(prepared, cur_edges)
            if m:
                moved = transfer(temp, m.pairs, cur_edges, ids)
                est[list(ids)] = moved[list(ids)]
        joints.append(est)
        previous = image
    return np.stack(joints)
