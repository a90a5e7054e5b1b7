"""Particle smoothing on a tree of 2D points: a filter pass, then backward simulation.

The model is a tree of joints with a pairwise link density f_c(x_c | x_parent(c)) on every
edge, a local likelihood g_k(x_k) at every joint (observation and colour) and a flat prior
on the root. Backward simulation (Godsill, Doucet & West, JASA 2004) needs a filter whose
weights at the node it starts from hold all the evidence; on a chain that is the filter
run from one end to the other. On a tree with branches (the neck has the head and both
arms) the filter therefore runs from the free ends toward the root, merging the branches'
evidence at the node where they meet, and the backward draws go from the root out to the
free ends:

    filter, leaves first:  w_k^(i) ∝ g_k(x_k^(i)) prod_c m_c(x_k^(i)) / q_k(x_k^(i)),
                           m_c(x) = sum_j w_c^(j) f_c(x_c^(j) | x)
    draw the root:         x~_r = x_r^(i) with probability w_r^(i)
    and down each link:    x~_c = x_c^(j) with probability ∝ w_c^(j) f_c(x_c^(j) | x~_parent)

On a chain rooted at its first node this is exactly Godsill et al.'s algorithm with the
chain read from its last node; each draw is one sample of p(x_1:K | y_1:K), and the
estimate is the mean of many draws. The flat root prior makes the model the same whichever
joint is called the root. Everything is in log weights with log-sum-exp. The tests check
the draws against the exact Kalman/Rauch-Tung-Striebel answer on a linear-Gaussian chain
and tree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


def logsumexp(a, axis=None, keepdims: bool = False):
    """log sum exp(a) along ``axis`` (scipy.special.logsumexp's result for real input,
    -inf where every term is; without its checks, which cost more than the sums here)."""
    a = np.asarray(a, np.float64)
    top = np.max(a, axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - top), axis=axis, keepdims=True)) + top
    if not keepdims:
        out = np.squeeze(out, axis=axis) if axis is not None else out.reshape(())
    return out if np.ndim(out) else float(out)


class TreeModel(Protocol):
    """What the smoother needs to know about the joints (k: joint index)."""

    def propose(self, k: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, list]:
        """(n, 2) particles of joint k from its own importance function, and the mixture's
        components: a list of (share, log-density callable) the smoother combines."""

    def log_local(self, k: int, x: np.ndarray) -> np.ndarray:
        """(n,) log g_k at particles x (n, 2): observation and colour."""

    def log_link(self, c: int, x_parent: np.ndarray, x_child: np.ndarray) -> np.ndarray:
        """(P, C) log f_c(x_child | x_parent) for every parent/child particle pair."""

    def sample_parent(self, c: int, x_child: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(n, 2) draws of the parent's position given the child's (the link reversed)."""


@dataclass(frozen=True)
class Filtered:
    """One joint's particles after the filter pass: x (N, 2), log weights (N,), normalised."""

    x: np.ndarray
    logw: np.ndarray


def _children(parents: np.ndarray, nodes) -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {k: [] for k in nodes}
    for k in nodes:
        p = int(parents[k])
        if p >= 0 and p in kids:
            kids[p].append(k)
    return kids


def leaves_first(parents: np.ndarray, nodes) -> list[int]:
    """The nodes ordered so that every node comes after all of its children."""
    nodes = list(nodes)
    kids = _children(parents, nodes)
    order: list[int] = []

    def visit(k: int) -> None:
        for c in kids[k]:
            visit(c)
        order.append(k)

    for r in (k for k in nodes if int(parents[k]) not in nodes):
        visit(r)
    return order


def filter_pass(model: TreeModel, parents: np.ndarray, nodes, n: int, share: float,
                rng: np.random.Generator) -> dict[int, Filtered]:
    """Particles and weights of every node, leaves first.

    A share ``share`` of each node's particles is propagated from its children's filtered
    particles through the link (reversed); the rest comes from ``model.propose``.
    """
    kids = _children(parents, nodes)
    out: dict[int, Filtered] = {}
    for k in leaves_first(parents, nodes):
        n_prop = int(round(share * n)) if kids[k] else 0
        x_own, components = model.propose(k, n - n_prop, rng)
        xs, own_parts, child_shares = [x_own], [], {}
        own_share = (n - n_prop) / n
        for s, logpdf in components:
            own_parts.append((np.log(own_share * s), logpdf))
        if n_prop:
            per = np.diff(np.linspace(0, n_prop, len(kids[k]) + 1).round().astype(int))
            for c, m in zip(kids[k], per, strict=True):
                f = out[c]
                pick = rng.choice(len(f.x), size=m, p=np.exp(f.logw))
                xs.append(model.sample_parent(c, f.x[pick], rng))
                child_shares[c] = np.log(m / n)
        x = np.concatenate(xs)
        # each child's message at x, once: it is both a proposal component (the particles
        # propagated from that child) and a factor of the weight
        msgs = {c: _message(model, c, out[c])(x) for c in kids[k]}
        log_q = logsumexp(np.stack([lw + fn(x) for lw, fn in own_parts]
                                   + [lw + msgs[c] for c, lw in child_shares.items()]), axis=0)
        logw = model.log_local(k, x) - log_q
        for c in kids[k]:
            logw = logw + msgs[c]
        logw = np.where(np.isfinite(logw), logw, -np.inf)
        if not np.isfinite(logw).any():
            logw = np.zeros(len(x))
        out[k] = Filtered(x, logw - logsumexp(logw))
    return out


def _message(model: TreeModel, c: int, f: Filtered):
    """x -> log sum_j w_c^(j) f_c(x_c^(j) | x): child c's evidence about its parent at x
    (through the model's fused ``log_message`` where it has one)."""
    fused = getattr(model, "log_message", None)
    if fused is not None:
        return lambda x: fused(c, x, f.x, f.logw)
    return lambda x: logsumexp(model.log_link(c, x, f.x) + f.logw[None, :], axis=1)


def backward_draws(model: TreeModel, parents: np.ndarray, filtered: dict[int, Filtered],
                   draws: int, rng: np.random.Generator) -> dict[int, np.ndarray]:
    """``draws`` samples of the smoothing distribution: node -> (draws, 2).

    A model may draw down a link in one pass (``draw_given_parent(c, x_parent, x_child,
    logw, u)``, the chain's kernel), or, better, from what its ``log_message`` for that
    link kept in the filter pass (``draw_from_message(c, parent, x_parent, x_child, logw,
    u)``, ``parent`` the drawn parent particles' indices in ``x_parent``): the same draws
    without evaluating the link density again."""
    order = leaves_first(parents, filtered)[::-1]  # parents before children
    picked: dict[int, np.ndarray] = {}
    chosen: dict[int, np.ndarray] = {}  # the drawn particles' indices
    for k in order:
        f = filtered[k]
        p = int(parents[k])
        fused = getattr(model, "draw_given_parent", None)
        kept = getattr(model, "draw_from_message", None)
        if p < 0 or p not in filtered:
            idx = rng.choice(len(f.x), size=draws, p=np.exp(f.logw))
        elif kept is not None:  # from what the filter's message of this link kept
            idx = kept(k, chosen[p], filtered[p].x, f.x, f.logw, rng.random(draws))
        elif fused is not None:  # the same draw in one pass (the model's kernel)
            idx = fused(k, picked[p], f.x, f.logw, rng.random(draws))
        else:
            logp = model.log_link(k, picked[p], f.x) + f.logw[None, :]  # (draws, N)
            logp -= logsumexp(logp, axis=1, keepdims=True)
            cdf = np.cumsum(np.exp(logp), axis=1)
            u = rng.random((draws, 1)) * cdf[:, -1:]
            idx = np.minimum((cdf < u).sum(axis=1), len(f.x) - 1)
        chosen[k] = np.asarray(idx, np.int64)
        picked[k] = f.x[idx]
    return picked


def smooth(model: TreeModel, parents, nodes, *, particles: int, draws: int, share: float,
           rng: np.random.Generator) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Smoothed mean (2,) and spread (2,) standard deviation per node."""
    parents = np.asarray(parents)
    filtered = filter_pass(model, parents, nodes, particles, share, rng)
    picked = backward_draws(model, parents, filtered, draws, rng)
    return ({k: v.mean(axis=0) for k, v in picked.items()},
            {k: v.std(axis=0) for k, v in picked.items()})
