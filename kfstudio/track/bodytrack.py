"""Coarse head and body tracking by two particle filters, and pruning V with them (paper 5.2).

Each region is a quadrangle: the body's corners are the shoulders and hips, the head's a
rectangle on the neck -> head axis. A filter tracks a similarity (centre, log scale,
rotation) of the reference key frame's quadrangle; the likelihood of a particle is
exp(-SSD / T), SSD the mean squared RGB difference between the reference's colours at a
grid of points inside the quadrangle and the frame's colours at the same points mapped by
the particle. Particles follow a random walk, and a share is drawn around the coarse
localisation of the frame (the key frames' head-and-torso templates, ``localise``), which
initialises the filters without user help and lets a lost one recover. A region is
reported in a frame only where its estimate's colours fit the reference's (SSD at most
``body_fit``) and in a video only where the median frame's do: a player in other clothes
than the reference key frame's has no region to follow, and pruning with one that follows
nothing removes the true pairs.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..model import Keyframe, Skeleton
from .chain import sample_colours
from .config import LocaliseConfig

REGIONS = ("head", "body")
GRID = np.linspace(0.1, 0.9, 10)
ARM_LINKS = (("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"),
             ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"))


def quadrangles(joints: np.ndarray, skeleton: Skeleton) -> np.ndarray | None:
    """(2, 4, 2) head and body quadrangles from joints (J, 3), or None if a joint is unseen."""
    names = ("head", "neck", "r_shoulder", "l_shoulder", "l_hip", "r_hip")
    if any(n not in skeleton.joints for n in names):
        return None
    j = {n: joints[skeleton.index(n)] for n in names}
    if any(v[2] <= 0 for v in j.values()):
        return None
    body = np.array([j["r_shoulder"][:2], j["l_shoulder"][:2], j["l_hip"][:2], j["r_hip"][:2]])
    neck, head = j["neck"][:2], j["head"][:2]
    u = head - neck
    n = np.array([-u[1], u[0]]) * 0.45
    low, top = neck + 0.2 * u, head + 0.6 * u
    head_q = np.array([low - n, low + n, top + n, top - n])
    return np.stack([head_q, body])


def quad_points(quad: np.ndarray) -> np.ndarray:
    """(G*G, 2) points of a bilinear grid inside a quadrangle (4, 2)."""
    u, v = np.meshgrid(GRID, GRID)
    u, v = u.ravel()[:, None], v.ravel()[:, None]
    a, b, c, d = quad
    return (1 - v) * ((1 - u) * a + u * b) + v * ((1 - u) * d + u * c)


def _similarity(points: np.ndarray, centre: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Points (P, 2) about ``centre`` mapped by states (N, 4) = (cx, cy, log s, theta)."""
    s = np.exp(states[:, 2])
    c, si = np.cos(states[:, 3]) * s, np.sin(states[:, 3]) * s
    rel = points - centre
    x = c[:, None] * rel[:, 0] - si[:, None] * rel[:, 1] + states[:, :1]
    y = si[:, None] * rel[:, 0] + c[:, None] * rel[:, 1] + states[:, 1:2]
    return np.stack([x, y], axis=-1)


def reference_keyframe(keyframes: Iterable[Keyframe], skeleton: Skeleton):
    """The first key frame with a crop and both quadrangles, and those quadrangles."""
    for k in keyframes:
        if k.crop is None or k.mirrored:
            continue
        q = quadrangles(k.joints, skeleton)
        if q is not None:
            return k, q
    return None, None


def track_quadrangles(frames: Iterable[np.ndarray], boxes: np.ndarray,
                      keyframes: Iterable[Keyframe], skeleton: Skeleton,
                      cfg: LocaliseConfig) -> np.ndarray:
    """(N, 2, 4, 2) head and body quadrangles per frame: NaN when no key frame shows them,
    and a region's NaN where its estimate does not fit the reference's colours
    (``cfg.body_fit``; ``_fitting``)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    ref, ref_q = reference_keyframe(keyframes, skeleton)
    out = np.full((len(boxes), 2, 4, 2), np.nan)
    if ref is None:
        return out
    rng = np.random.default_rng(cfg.seed)
    corner = np.array(ref.box[:2])
    ref_h = max(ref.box[3] - ref.box[1], 1.0)
    centres = ref_q.mean(axis=1)
    grids = [quad_points(q) for q in ref_q]
    templates = [sample_colours(ref.crop, g - corner) for g in grids]
    states = [None, None]
    n = cfg.body_particles
    fits = np.full((len(boxes), 2), np.inf)  # colour SSD of each region's estimate
    for f, image in enumerate(frames):
        if f >= len(boxes):
            break
        box = boxes[f]
        h = max(box[3] - box[1], 1.0)
        walk = np.array([cfg.body_walk[0] * h, cfg.body_walk[0] * h, cfg.body_walk[1],
                         cfg.body_walk[2]])
        for r in range(2):
            # where the coarse localisation puts the reference's quadrangle in this frame
            guess = np.array([*(box[:2] + (centres[r] - corner) * h / ref_h),
                              np.log(h / ref_h), 0.0])
            if states[r] is None:
                x = guess + 2 * walk * rng.standard_normal((n, 4))
            else:
                m = int(round(cfg.body_reinit * n))
                x = np.concatenate([states[r][m:] + walk * rng.standard_normal((n - m, 4)),
                                    guess + walk * rng.standard_normal((m, 4))])
            pts = _similarity(grids[r], centres[r], x)
            ssd = ((sample_colours(image, pts) - templates[r][None]) ** 2).mean(axis=(1, 2))
            logw = -ssd / max(cfg.body_temperature, 1e-9)
            w = np.exp(logw - logw.max())
            w /= w.sum()
            est = w @ x
            fits[f, r] = ((sample_colours(image, _similarity(grids[r], centres[r], est[None])[0])
                           - templates[r]) ** 2).mean()
            out[f, r] = _similarity(ref_q[r], centres[r], est[None])[0]
            states[r] = x[_systematic(w, rng)]
    return _fitting(out, fits, cfg.body_fit)


def _fitting(quads: np.ndarray, fits: np.ndarray, limit: float) -> np.ndarray:
    """The quadrangles with a region NaN in the frames where its colour SSD is above
    ``limit``, and in every frame when the median frame's is (the reference is someone
    else: a frame that happens to fit is chance)."""
    out = quads.copy()
    seen = np.isfinite(fits)
    for r in range(fits.shape[1]):
        bad = fits[:, r] > limit
        if seen[:, r].any() and np.median(fits[seen[:, r], r]) > limit:
            bad[:] = True
        out[bad, r] = np.nan
    return out


def _systematic(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    pos = (rng.random() + np.arange(len(w))) / len(w)
    return np.minimum(np.searchsorted(np.cumsum(w), pos), len(w) - 1)


# -- pruning V ----------------------------------------------------------------------------------
def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, S) distance of points (n, 2) to segments a -> b (S, 2)."""
    ab = b - a
    t = np.einsum("nsk,sk->ns", points[:, None, :] - a[None], ab) / np.maximum(
        np.einsum("sk,sk->s", ab, ab), 1e-12)
    near = a[None] + np.clip(t, 0, 1)[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - near, axis=2)


def _sides(quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = quads.reshape(-1, 2)
    b = np.roll(quads, -1, axis=1).reshape(-1, 2)
    return a, b


def prunable_sides(keyframe: Keyframe, skeleton: Skeleton, tolerance: float) -> np.ndarray:
    """Per key-frame edge point, the quadrangle side (0..7) it lies on, or -1 for arm points
    and points near no side (never pruned)."""
    q = quadrangles(keyframe.joints, skeleton)
    pts = keyframe.edges.points
    out = np.full(len(pts), -1, np.int64)
    if q is None or len(pts) == 0:
        return out
    tol = tolerance * (keyframe.box[3] - keyframe.box[1])
    d = _segment_distances(pts, *_sides(q))
    side = d.argmin(axis=1)
    best = d[np.arange(len(pts)), side]
    arm = [(skeleton.index(a), skeleton.index(b)) for a, b in ARM_LINKS]
    arm = [(i, j) for i, j in arm if keyframe.joints[i, 2] > 0 and keyframe.joints[j, 2] > 0]
    if arm:
        j = keyframe.joints[:, :2]
        d_arm = _segment_distances(pts, j[[i for i, _ in arm]], j[[k for _, k in arm]]).min(1)
    else:
        d_arm = np.full(len(pts), np.inf)
    keep = (best <= tol) & (best < d_arm)
    out[keep] = side[keep]
    return out


def allowed_pairs(sides: np.ndarray, frame_points: np.ndarray, quads: np.ndarray,
                  tolerance_px: float) -> np.ndarray | None:
    """(n_A, n_B) bool: may key-frame point i match frame point j? None if nothing is pruned
    (no quadrangle in this frame); a key-frame point on a region the frame lacks (NaN) is not
    pruned."""
    seen = np.isfinite(quads).reshape(len(quads), -1).all(axis=1)  # per region
    if not seen.any() or len(frame_points) == 0:
        return None
    d = _segment_distances(frame_points, *_sides(np.where(seen[:, None, None], quads, 0.0)))
    near = d <= tolerance_px  # (n_B, 8): 4 sides per region, head's first
    allowed = np.ones((len(sides), len(frame_points)), bool)
    on = (sides >= 0) & seen[np.clip(sides, 0, None) // 4]
    allowed[on] = near[:, sides[on]].T
    return allowed
