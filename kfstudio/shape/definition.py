"""The exact definition of the topological type of a 4-point-line complex (DESIGN section 2).

Shared by the fast kernels and the slow reference so that both read the same constants.
Digits run in this order: points (4), directions (6), sides (12), lines (4); code =
sum d_k 3^(m-1-k) over the m digits of the selected parts, d = sign + 1.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

ALL_PARTS: tuple[str, ...] = ("points", "directions", "sides", "lines")
PAPER_PARTS: tuple[str, ...] = ("points", "directions", "sides")
DIGITS_PER_PART = {"points": 4, "directions": 6, "sides": 12, "lines": 4}

EPS_DET = 1e-9  # determinants and dot products
EPS_ANGLE = 1e-12  # differences of wrapped tangent angles

# Canonical label triples for the "points" and "lines" digits, 0-based labels.
TRIPLES: tuple[tuple[int, int, int], ...] = ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3))
# Label pairs i < j for the "directions" digits.
PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
# Ordered pairs (i, j), i != j, lexicographic, for the "sides" digits: sign(q_j . p_i).
ORDERED_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (i, j) for i in range(4) for j in range(4) if i != j
)


def normalise_parts(parts: Iterable[str] | str | None) -> tuple[str, ...]:
    """The selected parts in canonical order; ``None`` or "all" means all four."""
    if parts is None or parts == "all":
        return ALL_PARTS
    if isinstance(parts, str):
        parts = (parts,)
    chosen = set(parts)
    unknown = chosen - set(ALL_PARTS)
    if unknown:
        raise ValueError(f"unknown type parts {sorted(unknown)}; choose from {list(ALL_PARTS)}")
    if not chosen:
        raise ValueError("at least one type part must be selected")
    return tuple(p for p in ALL_PARTS if p in chosen)


def digit_weights(parts: Iterable[str] | str | None) -> dict[str, np.ndarray]:
    """Weight 3^(m-1-k) of every digit of every part, 0 for switched-off parts (int64)."""
    parts = normalise_parts(parts)
    m = sum(DIGITS_PER_PART[p] for p in parts)
    weights, k = {}, 0
    for name in ALL_PARTS:
        count = DIGITS_PER_PART[name]
        if name in parts:
            weights[name] = np.array([3 ** (m - 1 - (k + d)) for d in range(count)], np.int64)
            k += count
        else:
            weights[name] = np.zeros(count, np.int64)
    return weights


def wrap_angle(angles) -> np.ndarray:
    """Undirected angles wrapped to (-pi/2, pi/2]."""
    psi = np.mod(np.asarray(angles, dtype=np.float64), np.pi)
    return np.where(psi > np.pi / 2, psi - np.pi, psi)


def tangent_lines(points: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Lines q_i = (-sin psi, cos psi, sin psi x - cos psi y), (n, 3), scale-free (a, 1, b)."""
    psi = wrap_angle(angles)
    s, c = np.sin(psi), np.cos(psi)
    return np.stack([-s, c, s * points[:, 0] - c * points[:, 1]], axis=1)
