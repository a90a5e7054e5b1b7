"""The chain prior on the skeleton with colour, smoothed by backward simulation (paper 5.3).

Scaled Prismatic Model (Morris & Rehg 1998): each link from joint p to its child k is
P_k = P_p + l_k (cos theta_k, sin theta_k), l_k ~ N(l_k^R, sigma_k^2),
theta_k ~ N(theta_k^R, delta_k^2), with l^R and theta^R from the matched key frame (lengths
scaled by the frame's region size). The transferred estimate y_k of a joint is an
observation with density (1 - rho) N(P_k, gamma^2 I) + rho / A (A the region's area), and
the L x L colour patch at the key frame's joint gives p(z | P_k) = exp(-lambda z); the two
multiply (the paper's eq. 8). Importance functions: normals at y_k, normals where the key
frame's intensity profile of the link fits the frame best (searched from the parent's
observation), and a share propagated through the link prior (see ``smoother``).
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from ..model import PROVENANCE, Keyframe, Library, Skeleton
from ._chain_kernel import (
    draw_children,
    draw_from_cdf,
    link_message,
    link_message_cdf,
    log_link_matrix,
    patch_costs,
)
from .config import LocaliseConfig
from .keyframes import half_joints
from .pool import map_chunks
from .smoother import smooth

PROFILE_SAMPLES = 12
SEARCH_ANGLES = np.linspace(-0.9, 0.9, 19)  # rad about the key frame's link angle
SEARCH_LENGTHS = (0.8, 1.0, 1.2)  # x the key frame's link length
SEARCH_HITS = 2
# a link's running sums kept for the backward draws up to this many parent x child entries
# (8 bytes each: 150 x 150 particles, the default, is 0.2 MB a link)
CDF_ENTRIES = 1 << 20


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def sample_colours(image: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(..., 3) float colours in [0, 1] at pixel positions pts (..., 2) (nearest, clamped)."""
    h, w = image.shape[:2]
    xi = np.clip(np.rint(pts[..., 0]), 0, w - 1).astype(np.int64)
    yi = np.clip(np.rint(pts[..., 1]), 0, h - 1).astype(np.int64)
    return image[yi, xi].astype(np.float32) / 255.0


def link_profile(image: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., S, 3) colours along segments a -> b (a, b: (..., 2))."""
    t = np.linspace(0.1, 0.9, PROFILE_SAMPLES)[:, None]
    pts = a[..., None, :] + t * (b - a)[..., None, :]
    return sample_colours(image, pts)


def _isotropic_logpdf(centre: np.ndarray, gamma: float) -> Callable[[np.ndarray], np.ndarray]:
    """x (n, 2) -> log N(x; centre, gamma^2 I) (scipy's frozen normal costs more to build
    than to evaluate at this size)."""
    centre = np.asarray(centre, np.float64)
    const = -np.log(2 * np.pi * gamma * gamma)
    return lambda x: const - 0.5 * np.sum((x - centre) ** 2, axis=1) / (gamma * gamma)


def patch_cost_reference(image: np.ndarray, x: np.ndarray, want: np.ndarray) -> np.ndarray:
    """(n,) mean squared difference between ``want`` (L, L, 3) in [0, 1] and the frame's
    L x L patches centred at x (n, 2), in plain numpy (the check of ``patch_costs``)."""
    size = want.shape[0]
    off = np.arange(size) - size // 2
    grid = np.stack(np.meshgrid(off, off, indexing="xy"), axis=-1)  # (L, L, 2) as x, y
    got = sample_colours(image, x[:, None, None, :] + grid[None])
    return ((got - want[None]) ** 2).mean(axis=(1, 2, 3))


def log_link_reference(x_parent: np.ndarray, x_child: np.ndarray, length: float,
                       angle: float, sigma: float, delta: float) -> np.ndarray:
    """(P, C) log density of the link in plain numpy (the check of ``_chain_kernel``)."""
    d = x_child[None, :, :] - x_parent[:, None, :]
    r = np.maximum(np.hypot(d[..., 0], d[..., 1]), 0.05 * length)
    a = np.arctan2(d[..., 1], d[..., 0])
    return (-0.5 * ((r - length) / sigma) ** 2 - 0.5 * (_wrap(a - angle) / delta) ** 2
            - np.log(r) - np.log(2 * np.pi * sigma * delta))


class SkeletonChain:
    """The tree model of one body half in one frame, for ``smoother.smooth``."""

    def __init__(self, image: np.ndarray, keyframe: Keyframe, skeleton: Skeleton, ids,
                 observed: np.ndarray, box, cfg: LocaliseConfig, colour: bool):
        self.image, self.key, self.cfg, self.colour = image, keyframe, cfg, colour
        self.y = observed[:, :2]
        self.ids = [j for j in ids if keyframe.joints[j, 2] > 0 and observed[j, 2] > 0]
        height = max(box[3] - box[1], 1.0)
        scale = height / max(keyframe.box[3] - keyframe.box[1], 1.0)
        self.gamma = cfg.gamma * height
        self.log_uniform = -np.log(max((box[2] - box[0]) * height, 1.0))
        self.parents = np.array([p if p in self.ids else -1 for p in skeleton.parents])
        ref = keyframe.joints[:, :2]
        self.length, self.angle, self.sigma, self.delta = {}, {}, {}, {}
        for k in self.ids:
            p = self.parents[k]
            if p < 0:
                continue
            d = ref[k] - ref[p]
            self.length[k] = max(float(np.hypot(*d)) * scale, 1.0)
            self.angle[k] = float(np.arctan2(d[1], d[0]))
            self.sigma[k] = cfg.sigma_of(skeleton.joints[k]) * self.length[k]
            self.delta[k] = cfg.delta_of(skeleton.joints[k])
        self.hits = {k: self._search(k) for k in self.length}
        # per child joint: the parent particles and child weights of its last message, with
        # their running sums (``draw_from_message``)
        self._cdf: dict[int, tuple] = {}

    # -- importance ------------------------------------------------------------------------
    def _search(self, k: int) -> np.ndarray:
        """End points (SEARCH_HITS, 2) of the frame segments from the parent's observation
        whose colour profile best fits the key frame's profile of link p -> k."""
        if self.key.crop is None:
            return np.zeros((0, 2))
        p = self.parents[k]
        corner = np.array(self.key.box[:2])
        ref = self.key.joints[:, :2] - corner
        want = link_profile(self.key.crop, ref[p], ref[k])
        ang = self.angle[k] + SEARCH_ANGLES
        lengths = self.length[k] * np.array(SEARCH_LENGTHS)
        ends = self.y[p] + (lengths[:, None, None]
                            * np.stack([np.cos(ang), np.sin(ang)], axis=1)[None])
        ends = ends.reshape(-1, 2)
        got = link_profile(self.image, np.broadcast_to(self.y[p], ends.shape), ends)
        cost = ((got - want) ** 2).mean(axis=(1, 2))
        return ends[np.argsort(cost)[:SEARCH_HITS]]

    def propose(self, k: int, n: int, rng: np.random.Generator):
        centres = [self.y[k]] + list(self.hits.get(k, ()))
        shares = [1.0]
        if len(centres) > 1:
            s = self.cfg.search_share / (1 - self.cfg.rho1)
            shares = [1 - s] + [s / (len(centres) - 1)] * (len(centres) - 1)
        counts = rng.multinomial(n, shares)
        x = np.concatenate([c + self.gamma * rng.standard_normal((m, 2))
                            for c, m in zip(centres, counts, strict=True)])
        comps = [(s, _isotropic_logpdf(c, self.gamma)) for c, s in zip(centres, shares,
                                                                          strict=True)]
        return x, comps

    # -- densities ---------------------------------------------------------------------------
    def log_local(self, k: int, x: np.ndarray) -> np.ndarray:
        d2 = np.sum((x - self.y[k]) ** 2, axis=1)
        log_n = -0.5 * d2 / self.gamma**2 - np.log(2 * np.pi * self.gamma**2)
        out = np.logaddexp(np.log(1 - self.cfg.rho) + log_n,
                           np.log(max(self.cfg.rho, 1e-300)) + self.log_uniform)
        if self.colour and self.key.patches is not None:
            out = out - self.cfg.colour_lambda * self.patch_cost(k, x)
        return out

    def patch_cost(self, k: int, x: np.ndarray) -> np.ndarray:
        """(n,) mean squared RGB difference in [0, 1] between the key frame's patch at joint
        k and the frame's patches at x (n, 2) (``patch_cost_reference`` in numba)."""
        want = self.key.patches[k].astype(np.float32) / np.float32(255.0)
        return patch_costs(self.image, np.ascontiguousarray(x, np.float64), want)

    def draw_given_parent(self, c: int, x_parent: np.ndarray, x_child: np.ndarray,
                          logw: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(P,) child particle indices, one drawn per parent position with probability
        proportional to w_j f_c(x_child_j | x_parent_i), u (P,) uniform (fused, for
        ``smoother.backward_draws``)."""
        return draw_children(np.ascontiguousarray(x_parent, np.float64),
                             np.ascontiguousarray(x_child, np.float64),
                             np.ascontiguousarray(logw, np.float64), u, *self._link_args(c))

    def log_link(self, c: int, x_parent: np.ndarray, x_child: np.ndarray) -> np.ndarray:
        return log_link_matrix(np.ascontiguousarray(x_parent, np.float64),
                               np.ascontiguousarray(x_child, np.float64), *self._link_args(c))

    def log_message(self, c: int, x_parent: np.ndarray, x_child: np.ndarray,
                    logw: np.ndarray) -> np.ndarray:
        """(P,) log sum_j w_j f_c(x_child_j | x_parent_i), fused. The running sums of each
        row are kept (up to CDF_ENTRIES), so that the backward draws from these parent
        particles (``draw_from_message``) do not evaluate the link density again."""
        args = (np.ascontiguousarray(x_parent, np.float64),
                np.ascontiguousarray(x_child, np.float64),
                np.ascontiguousarray(logw, np.float64))
        if len(x_parent) * len(x_child) > CDF_ENTRIES:
            self._cdf.pop(c, None)
            return link_message(*args, *self._link_args(c))
        out, cdf = link_message_cdf(*args, *self._link_args(c))
        self._cdf[c] = (*args, cdf)
        return out

    def draw_from_message(self, c: int, parent: np.ndarray, x_parent: np.ndarray,
                          x_child: np.ndarray, logw: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``draw_given_parent`` for parents that are particles of the last message of link
        c (``parent``: their indices in ``x_parent``), from its kept running sums: the same
        draws (``_chain_kernel.draw_from_cdf``); computed afresh where none are kept for
        these particles."""
        kept = self._cdf.get(c)
        if kept is not None and all(np.array_equal(a, b) for a, b in
                                    zip(kept[:3], (x_parent, x_child, logw), strict=True)):
            return draw_from_cdf(kept[3], np.asarray(parent, np.int64), u)
        return self.draw_given_parent(c, np.asarray(x_parent)[parent], x_child, logw, u)

    def _link_args(self, c: int) -> tuple[float, float, float, float]:
        return (float(self.length[c]), float(self.angle[c]), float(self.sigma[c]),
                float(self.delta[c]))

    def sample_parent(self, c: int, x_child: np.ndarray, rng: np.random.Generator):
        n = len(x_child)
        length = np.abs(self.length[c] + self.sigma[c] * rng.standard_normal(n))
        angle = self.angle[c] + self.delta[c] * rng.standard_normal(n)
        return x_child - length[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])


def refine_joints(image: np.ndarray, keyframe: Keyframe, skeleton: Skeleton, ids,
                  observed: np.ndarray, box, cfg: LocaliseConfig, *, colour: bool,
                  rng: np.random.Generator) -> np.ndarray:
    """Smoothed joints (J, 4) of one half: the transferred ``observed`` (J, 4) with the
    joints in ``ids`` replaced by the chain's estimate; confidence becomes the posterior
    probability that the transferred estimate was an inlier."""
    out = np.array(observed, dtype=np.float64)
    model = SkeletonChain(image, keyframe, skeleton, ids, out, box, cfg, colour)
    if not model.ids:
        return out
    mean, _ = smooth(model, model.parents, model.ids, particles=cfg.particles,
                     draws=cfg.draws, share=cfg.rho1, rng=rng)
    for k, m in mean.items():
        d2 = float(np.sum((m - model.y[k]) ** 2))
        inlier = (1 - cfg.rho) * np.exp(-0.5 * d2 / model.gamma**2) / (2 * np.pi * model.gamma**2)
        outlier = cfg.rho * np.exp(model.log_uniform)
        out[k, :2] = m
        out[k, 3] = inlier / (inlier + outlier)
    return out


def refine_track_joints(open_frames: Callable, joints: np.ndarray, chosen: np.ndarray,
                        halves, provenance: np.ndarray, library: Library, boxes: np.ndarray,
                        cfg: LocaliseConfig, *, colour: bool, workers: int = 1,
                        progress: Callable[[int, int], None] | None = None,
                        frames=None) -> np.ndarray:
    """(N, J, 4) joints after the chain prior: every matched frame and half is smoothed with
    its chosen key frame; key frames' and users' joints are kept as they are.

    ``open_frames()`` returns a random-access reader of the video (picklable). Frames are
    independent (frame t uses the generator seeded (cfg.seed, t)), so they run in chunks
    across ``workers`` processes with the same result as one; ``progress(done, total)``.
    ``frames``: only these frames (the others are returned as given).
    """
    out = np.array(joints, dtype=np.float64)
    n = len(out)
    matched = PROVENANCE.index("matched")
    candidates = range(n) if frames is None else sorted({int(f) for f in frames})
    todo = [t for t in candidates if (provenance[t] == matched).any()
            and (np.asarray(chosen[t]) >= 0).any()]
    size = 16
    chunks = [todo[s : s + size] for s in range(0, len(todo), size)]
    args = [(c, out[c], np.asarray(chosen)[c], np.asarray(provenance)[c],
             np.asarray(boxes)[c]) for c in chunks]
    finished = [0]

    def done(i: int, res: np.ndarray) -> None:
        out[chunks[i]] = res
        finished[0] += len(chunks[i])
        if progress:
            progress(finished[0], len(todo))

    map_chunks(open_frames, _refine_chunk, args, workers=workers, init=_chain_init,
               init_args=(library, tuple(halves), cfg, colour), done=done, keep=False)
    return out


def _chain_init(worker: dict, library: Library, halves: tuple, cfg: LocaliseConfig,
                colour: bool) -> None:
    worker["chain"] = (library, halves, cfg, colour)


def _refine_chunk(worker: dict, frames, joints, chosen, provenance, boxes) -> np.ndarray:
    library, halves, cfg, colour = worker["chain"]
    reader, sk = worker["frames"], library.skeleton
    matched = PROVENANCE.index("matched")
    out = np.array(joints, dtype=np.float64)
    for i, t in enumerate(frames):
        image = reader[int(t)]
        image = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        for h, half in enumerate(halves):
            k = int(chosen[i, h])
            ids = [j for j in half_joints(sk, half) if provenance[i, j] == matched]
            if k < 0 or not ids:
                continue
            rng = np.random.default_rng((cfg.seed, int(t), h))
            out[i] = refine_joints(image, library.keyframes[k], sk, ids, out[i], boxes[i], cfg,
                                   colour=colour, rng=rng)
    return out
