"""Numba kernels of the chain pass: the link density (its numpy form
``chain.log_link_reference`` is the reference), the backward draw down a link (reference: the
numpy path of ``smoother.backward_draws``) and the colour patch cost (reference:
``chain.patch_cost_reference``); tests compare each with its reference on random input."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _link(px, py, cx, cy, length, c, sn, inv_s, inv_dl, floor, const):
    """log f(child | parent): the link's angle is read in the frame turned by the key
    frame's angle (c, sn its cosine and sine), which is the wrapped difference of the two
    angles without a modulo (equal to rounding; 40% faster)."""
    dx, dy = cx - px, cy - py
    r = max(math.sqrt(dx * dx + dy * dy), floor)
    a = math.atan2(dy * c - dx * sn, dx * c + dy * sn)
    if dx == 0.0 and dy == 0.0:  # no direction: read as 0 rad, as the reference does
        a = math.atan2(-sn, c)
    u, v = (r - length) * inv_s, a * inv_dl
    return -0.5 * u * u - 0.5 * v * v - math.log(r) + const


@njit(cache=True, inline="always")
def _setup(length, angle, s, dl):
    """(cos angle, sin angle, 1 / s, 1 / dl, the length floor, the log normaliser)."""
    return (math.cos(angle), math.sin(angle), 1.0 / s, 1.0 / dl, 0.05 * length,
            -math.log(_TWO_PI * s * dl))


@njit(cache=True, inline="always")
def _weighted_row(px, py, xc, logw, row, length, c, sn, inv_s, inv_dl, floor, const):
    """row_j = logw_j + log f(x_child_j | parent at (px, py)) for every child; its maximum."""
    top = -np.inf
    for j in range(xc.shape[0]):
        v = _link(px, py, xc[j, 0], xc[j, 1], length, c, sn, inv_s, inv_dl, floor,
                  const) + logw[j]
        row[j] = v
        if v > top:
            top = v
    return top


@njit(cache=True, inline="always")
def _running_sums(row, top):
    """row_j <- sum_{i <= j} exp(row_i - top), in place; the total."""
    total = 0.0
    for j in range(row.shape[0]):
        total += math.exp(row[j] - top)
        row[j] = total
    return total


@njit(cache=True, inline="always")
def _invert(sums, target):
    """The first index whose running sum reaches ``target`` (the last one at most)."""
    k = 0
    while k < sums.shape[0] - 1 and sums[k] < target:
        k += 1
    return k


@njit(cache=True, nogil=True)
def log_link_matrix(xp, xc, length, angle, s, dl):
    """(P, C) log f(x_child | x_parent) of the scaled prismatic link for every pair."""
    c, sn, inv_s, inv_dl, floor, const = _setup(length, angle, s, dl)
    out = np.empty((xp.shape[0], xc.shape[0]))
    for i in range(xp.shape[0]):
        for j in range(xc.shape[0]):
            out[i, j] = _link(xp[i, 0], xp[i, 1], xc[j, 0], xc[j, 1], length, c, sn, inv_s,
                              inv_dl, floor, const)
    return out


@njit(cache=True, nogil=True)
def link_message(xp, xc, logw, length, angle, s, dl):
    """(P,) log sum_j exp(logw_j) f(x_child_j | x_parent_i): a child's evidence about its
    parent at each of P positions (log-sum-exp per row, -inf where every term is)."""
    c, sn, inv_s, inv_dl, floor, const = _setup(length, angle, s, dl)
    n_c = xc.shape[0]
    row = np.empty(n_c)
    out = np.empty(xp.shape[0])
    for i in range(xp.shape[0]):
        top = _weighted_row(xp[i, 0], xp[i, 1], xc, logw, row, length, c, sn, inv_s,
                            inv_dl, floor, const)
        if top == -np.inf:
            out[i] = -np.inf
            continue
        total = 0.0
        for j in range(n_c):
            total += math.exp(row[j] - top)
        out[i] = top + math.log(total)
    return out


@njit(cache=True, nogil=True)
def link_message_cdf(xp, xc, logw, length, angle, s, dl):
    """``link_message`` and, per parent position i, the running sums (P, C) of
    exp(row_ij - max_j row_ij) that ``draw_children`` inverts (a row of zeros where every term
    is -inf): the backward draws down this link from any of these parent positions then cost
    a search (``draw_from_cdf``), not the link density again. Every value is the one those two
    kernels compute, in the same order."""
    c, sn, inv_s, inv_dl, floor, const = _setup(length, angle, s, dl)
    n_c = xc.shape[0]
    cdf = np.empty((xp.shape[0], n_c))
    out = np.empty(xp.shape[0])
    for i in range(xp.shape[0]):
        row = cdf[i]
        top = _weighted_row(xp[i, 0], xp[i, 1], xc, logw, row, length, c, sn, inv_s,
                            inv_dl, floor, const)
        if top == -np.inf:
            out[i] = -np.inf
            row[:] = 0.0
            continue
        out[i] = top + math.log(_running_sums(row, top))
    return out, cdf


@njit(cache=True, nogil=True)
def draw_from_cdf(cdf, parent, u):
    """(D,) index of the child particle drawn for each parent particle ``parent`` (D,)
    (rows of ``link_message_cdf``'s running sums), by inverting at u_d x the row's total;
    0 where the row is all zeros. Equal to ``draw_children`` at those parents' positions."""
    n_c = cdf.shape[1]
    out = np.zeros(parent.shape[0], np.int64)
    if n_c == 0:
        return out
    for d in range(parent.shape[0]):
        row = cdf[parent[d]]
        total = row[n_c - 1]
        if total > 0.0:
            out[d] = _invert(row, u[d] * total)
    return out


@njit(cache=True, nogil=True)
def draw_children(xp, xc, logw, u, length, angle, s, dl):
    """(P,) index of the child particle drawn for each parent position: j with probability
    proportional to exp(logw_j) f(x_child_j | x_parent_i), by inverting the cumulative sum at
    u_i x its total (u (P,) uniform in [0, 1)); 0 where every term is -inf."""
    c, sn, inv_s, inv_dl, floor, const = _setup(length, angle, s, dl)
    n_c = xc.shape[0]
    row = np.empty(n_c)
    out = np.zeros(xp.shape[0], np.int64)
    for i in range(xp.shape[0]):
        top = _weighted_row(xp[i, 0], xp[i, 1], xc, logw, row, length, c, sn, inv_s,
                            inv_dl, floor, const)
        if top == -np.inf:
            continue
        out[i] = _invert(row, u[i] * _running_sums(row, top))
    return out


@njit(cache=True, nogil=True)
def patch_costs(image, x, want):
    """(n,) mean squared difference between ``want`` (L, L, C) float32 colours in [0, 1] and
    the frame's L x L patches (nearest pixel, clamped) centred at x (n, 2) of ``image``
    (H, W, C) uint8."""
    h, w = image.shape[0], image.shape[1]
    size, ch = want.shape[0], want.shape[2]
    half = size // 2
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        total = 0.0
        for a in range(size):
            yi = min(max(np.rint(x[i, 1] + (a - half)), 0.0), h - 1.0)
            for b in range(size):
                xi = min(max(np.rint(x[i, 0] + (b - half)), 0.0), w - 1.0)
                for c in range(ch):
                    d = np.float32(image[int(yi), int(xi), c]) / np.float32(255.0) - want[a, b, c]
                    total += d * d
        out[i] = total / (size * size * ch)
    return out
