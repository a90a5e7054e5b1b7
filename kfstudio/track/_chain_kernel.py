"""Numba kernels of the chain prior's link density (the numpy form in ``chain.log_link``
is their reference; tests compare them on random particles)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _link(px, py, cx, cy, length, angle, s, dl, floor, const):
    dx, dy = cx - px, cy - py
    r = max(math.hypot(dx, dy), floor)
    a = (math.atan2(dy, dx) - angle + math.pi) % _TWO_PI - math.pi
    u, v = (r - length) / s, a / dl
    return -0.5 * u * u - 0.5 * v * v - math.log(r) + const


@njit(cache=True, nogil=True)
def log_link_matrix(xp, xc, length, angle, s, dl):
    """(P, C) log f(x_child | x_parent) of the scaled prismatic link for every pair."""
    floor = 0.05 * length
    const = -math.log(_TWO_PI * s * dl)
    out = np.empty((xp.shape[0], xc.shape[0]))
    for i in range(xp.shape[0]):
        for j in range(xc.shape[0]):
            out[i, j] = _link(xp[i, 0], xp[i, 1], xc[j, 0], xc[j, 1], length, angle, s, dl,
                              floor, const)
    return out


@njit(cache=True, nogil=True)
def link_message(xp, xc, logw, length, angle, s, dl):
    """(P,) log sum_j exp(logw_j) f(x_child_j | x_parent_i): a child's evidence about its
    parent at each of P positions (log-sum-exp per row, -inf where every term is)."""
    floor = 0.05 * length
    const = -math.log(_TWO_PI * s * dl)
    n_c = xc.shape[0]
    row = np.empty(n_c)
    out = np.empty(xp.shape[0])
    for i in range(xp.shape[0]):
        top = -np.inf
        for j in range(n_c):
            v = _link(xp[i, 0], xp[i, 1], xc[j, 0], xc[j, 1], length, angle, s, dl, floor,
                      const) + logw[j]
            row[j] = v
            if v > top:
                top = v
        if top == -np.inf:
            out[i] = -np.inf
            continue
        total = 0.0
        for j in range(n_c):
            total += math.exp(row[j] - top)
        out[i] = top + math.log(total)
    return out
