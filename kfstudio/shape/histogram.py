"""The type histogram H of an edge set: rows = points, columns = (type, canonical position)."""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..model import EdgeSet
from . import _kernel
from .definition import EPS_ANGLE, digit_weights, normalise_parts, tangent_lines, wrap_angle

MAX_POINTS = 65535  # subset keys for sampling pack 16 bits per index
SPARSE_LIMIT = 4_000_000  # kept subsets up to which the sparse form is built


@dataclass(frozen=True, eq=False)
class TypeHistogram:
    """Histogram of the 4-subsets of one edge set, dense or sparse (same meaning).

    Attributes:
        edges: the edge set it was built from.
        codes: (m,) int64, the distinct type codes present (no particular order).
        rho: sampling probability used (1.0 = every subset).
        radius: locality radius in px used, or None.
        seed: sampling seed.
        parts: type parts in the code.
        n_subsets: number of subsets counted.
        dense: (n, m, 4) int32 or None; dense[i, c, r] = subsets of type codes[c] in which
            point i has canonical position r. ``dense.reshape(n, 4 m)`` is H.
        sparse: H as a scipy.sparse matrix (n, 4 m) of float64, CSC (as listed subsets
            build it) or CSR, or None.
    """

    edges: EdgeSet
    codes: np.ndarray
    rho: float
    radius: float | None
    seed: int
    parts: tuple[str, ...]
    n_subsets: int
    dense: np.ndarray | None = None
    sparse: sp.csr_matrix | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_points(self) -> int:
        return len(self.edges)

    @property
    def counts(self) -> np.ndarray:
        """H as a dense (n, m, 4) int32 array (built from the sparse form when needed)."""
        if self.dense is not None:
            return self.dense
        if "dense" not in self._cache:
            dense = self.sparse.toarray().astype(np.int32).reshape(self.n_points, -1, 4)
            self._cache["dense"] = dense
        return self._cache["dense"]

    def csr(self) -> sp.csr_matrix:
        """H as a sparse (n, 4 m) float64 matrix by row, cached."""
        if isinstance(self.sparse, sp.csr_matrix):
            return self.sparse
        if "csr" not in self._cache:
            self._cache["csr"] = (self.sparse.tocsr() if self.sparse is not None else
                                  sp.csr_matrix(self.dense.reshape(self.n_points, -1)
                                                .astype(np.float64)))
        return self._cache["csr"]

    def csc(self) -> sp.csc_matrix:
        """H as a sparse (n, 4 m) float64 matrix by column, cached (what the sparse vote
        kernel reads on both sides)."""
        if isinstance(self.sparse, sp.csc_matrix):
            return self.sparse
        if "csc" not in self._cache:
            h = self.csr().tocsc()
            h.sort_indices()
            self._cache["csc"] = h
        return self._cache["csc"]

    def code_table(self) -> tuple[np.ndarray, np.ndarray]:
        """Hash table code -> column group of this histogram, cached (``_kernel``)."""
        if "table" not in self._cache:
            self._cache["table"] = _kernel.code_table(np.ascontiguousarray(self.codes))
        return self._cache["table"]

    def by_type(self, dtype=np.float64) -> np.ndarray:
        """H transposed to (m, 4, n) in ``dtype``, cached: gathering the types two shapes
        share is then a copy of contiguous blocks."""
        key = np.dtype(dtype).str
        if key not in self._cache:
            self._cache[key] = np.ascontiguousarray(self.counts.transpose(1, 2, 0), dtype=dtype)
        return self._cache[key]

    def matrix(self) -> np.ndarray:
        """H as a dense (n, 4 m) float64 array, columns ordered (type, position)."""
        return self.counts.reshape(self.n_points, -1).astype(np.float64)

    def row_norms(self) -> np.ndarray:
        """Euclidean norm of every row of H, (n,) float64."""
        if "norms" not in self._cache:
            if self.dense is None:
                h = self.sparse  # one stored value per (row, column)
                rows = (h.indices if isinstance(h, sp.csc_matrix)
                        else np.repeat(np.arange(self.n_points), np.diff(h.indptr)))
                norms = np.sqrt(np.bincount(rows, weights=h.data * h.data,
                                            minlength=self.n_points))
            else:
                d = self.dense
                norms = np.sqrt(np.einsum("imr,imr->i", d, d, dtype=np.float64))
            self._cache["norms"] = norms
        return self._cache["norms"]

    def same_sampling(self, other: TypeHistogram) -> bool:
        """Whether both were built with the same parts and locality (comparable types)."""
        return self.parts == other.parts and self.radius == other.radius


def pack_histogram(h: TypeHistogram) -> dict[str, np.ndarray] | None:
    """A sparse histogram's H as small arrays, to keep on disk (``unpack_histogram`` gives
    it back exactly): its codes, per column the number of stored rows, the rows (uint16,
    as ``MAX_POINTS`` allows) and the counts (the last two in the narrowest unsigned type
    that holds them).
    None for a dense one (an exact histogram is rebuilt faster than it is read)."""
    if h.sparse is None or not isinstance(h.sparse, sp.csc_matrix):
        return None
    data = h.sparse.data
    top = float(data.max()) if len(data) else 0.0
    if not np.array_equal(data, np.round(data)) or top >= 2**32:
        return None  # not counts: nothing to gain by packing
    per_column = np.diff(h.sparse.indptr)
    count_type, column_type = (_narrowest(top), _narrowest(per_column.max(initial=0)))
    return {"codes": np.asarray(h.codes, np.int64), "per_column": per_column.astype(column_type),
            "rows": h.sparse.indices.astype(np.uint16), "counts": data.astype(count_type),
            "n_subsets": np.array(h.n_subsets, np.int64)}


def _narrowest(top) -> type:
    """The narrowest unsigned integer type that holds 0..top (top < 2**32)."""
    return np.uint8 if top < 2**8 else np.uint16 if top < 2**16 else np.uint32


def unpack_histogram(edges: EdgeSet, arrays: dict, *, rho: float, radius: float | None,
                     seed: int, parts) -> TypeHistogram | None:
    """``pack_histogram``'s arrays as the histogram of ``edges`` built with these settings;
    None when they do not fit the edges (a damaged or foreign entry)."""
    try:
        codes = np.asarray(arrays["codes"], np.int64)
        per_column = np.asarray(arrays["per_column"], np.int64)
        rows = np.asarray(arrays["rows"], np.int32)
        counts = np.asarray(arrays["counts"], np.float64)
        n_subsets = int(arrays["n_subsets"])
    except (KeyError, TypeError, ValueError):
        return None
    n = len(edges)
    if len(per_column) != 4 * len(codes) or int(per_column.sum()) != len(rows) \
            or len(counts) != len(rows) or (len(rows) and int(rows.max()) >= n):
        return None
    indptr = np.zeros(len(per_column) + 1, np.int32)
    np.cumsum(per_column, out=indptr[1:])
    h = sp.csc_matrix((counts, rows, indptr), shape=(n, 4 * len(codes)))
    h.has_sorted_indices = False  # as built (``_sparse_from_lists``)
    return TypeHistogram(edges, codes, float(rho), radius, int(seed), normalise_parts(parts),
                         n_subsets, sparse=h)


def _check_edges(edges: EdgeSet) -> None:
    if not isinstance(edges, EdgeSet):
        raise TypeError(f"expected an EdgeSet, got {type(edges).__name__}")
    if len(edges) < 4:
        raise ValueError(f"a type histogram needs at least 4 points, got {len(edges)}")
    if len(edges) > MAX_POINTS:
        raise ValueError(f"at most {MAX_POINTS} points are supported, got {len(edges)}")


def kernel_inputs(edges: EdgeSet, parts: tuple[str, ...], radius: float | None = None,
                  *, neighbours: bool = False):
    """What the kernel reads: the rank order (by x, y, index), the rank-sorted homogeneous
    points and tangent lines, the pair digits and weights, the triple table; with
    ``neighbours`` also the neighbour lists ``_neighbours`` gives for ``radius``, and then
    only the pairs the kernel reads (x before y in rank order, y a neighbour of x) have
    their digits (the local pairs: a tenth of all on a frame, whose pair digits were a
    twentieth of its histogram's time)."""
    n = len(edges)
    order = np.lexsort((np.arange(n), edges.points[:, 1], edges.points[:, 0])).astype(np.int64)
    pts = edges.points[order]
    angles = edges.angles[order]
    ph = np.ascontiguousarray(np.column_stack([pts, np.ones(n)]))
    q = np.ascontiguousarray(tangent_lines(pts, angles))
    psi = np.ascontiguousarray(wrap_angle(angles))
    pw, ttable = _pair_weights_cached(parts), _kernel.triple_table_cached(parts)
    if not neighbours:
        return order, ph, q, _kernel.pair_digits(psi, ph, q, EPS_ANGLE), pw, ttable
    nbr, n_nbr, adj = _neighbours(ph[:, :2], radius)
    pd = _kernel.pair_digits_listed(psi, ph, q, EPS_ANGLE, nbr, n_nbr)
    return order, ph, q, pd, pw, ttable, (nbr, n_nbr, adj)


@functools.lru_cache(maxsize=16)
def _pair_weights_cached(parts: tuple[str, ...]) -> np.ndarray:
    table = _kernel.pair_weights(digit_weights(parts))
    table.setflags(write=False)
    return table


def _subsets_of(n_nbr: np.ndarray) -> np.ndarray:
    """C(c, 3) per point: the subsets it may lead (float64, exact below 2^53)."""
    c = np.asarray(n_nbr, dtype=np.float64)
    return c * (c - 1) * (c - 2) / 6


def _split_work(n_nbr: np.ndarray, workers: int) -> list[np.ndarray]:
    """Leftmost-point indices per worker, balanced by their C(neighbours, 3) subsets."""
    work = _subsets_of(n_nbr)
    if workers == 1:
        return [np.arange(len(work), dtype=np.int64)]
    loads = np.zeros(workers)
    groups: list[list[int]] = [[] for _ in range(workers)]
    for i in np.argsort(-work, kind="stable"):
        w = int(np.argmin(loads))
        groups[w].append(int(i))
        loads[w] += work[i]
    return [np.array(sorted(g), dtype=np.int64) for g in groups if g]


def _seed_mix(seed: int) -> np.uint64:
    return np.uint64((int(seed) * 0xD1B54A32D192ED03 + 0x8CB92BA72F3D8DD7) % (1 << 64))


def sample_threshold(rho: float) -> np.uint64:
    """53-bit threshold: a subset is kept when (hash >> 11) < threshold."""
    return np.uint64(min(int(rho * 2.0**53), 2**53))


def type_histogram(
    edges: EdgeSet,
    *,
    rho: float = 1.0,
    radius: float | None = None,
    seed: int = 0,
    parts=None,
    workers: int | None = None,
    representation: str = "auto",
) -> TypeHistogram:
    """Build H for ``edges``.

    With the defaults every 4-subset is counted exactly once. ``rho`` < 1 keeps each subset
    with probability rho, decided by a hash of its (original) point indices and ``seed``;
    ``radius`` keeps only subsets whose pairwise distances are all <= radius (px).
    ``representation`` "dense", "sparse" or "auto" (sparse when few subsets are kept, as
    with locality or sampling: then most entries of a dense H would be zero).
    """
    if representation not in ("auto", "dense", "sparse"):
        raise ValueError(f"representation must be auto, dense or sparse, got {representation!r}")
    _check_edges(edges)
    if not 0.0 < rho <= 1.0:
        raise ValueError(f"rho must be in (0, 1], got {rho}")
    if radius is not None and not radius > 0:
        raise ValueError(f"radius must be positive or None, got {radius}")
    parts = normalise_parts(parts)
    n = len(edges)
    order, ph, q, pd, pw, ttable, (nbr, n_nbr, adj) = kernel_inputs(edges, parts, radius,
                                                                    neighbours=True)
    # upper bound of the subsets enumerated: those whose later points are all neighbours
    work = int(_subsets_of(n_nbr).sum())
    workers = workers or min(2, os.cpu_count() or 1)
    # Two workers pay off only for large sets: their merge costs about as much as it saves
    # below about 30 M subsets (benchmarks/bench_matcher.py).
    groups = _split_work(n_nbr, workers if work * rho > 30_000_000 else 1)
    expect = max(64, min(int(work * rho) // 16 + 64, 4096))
    if representation == "auto":
        # sparse pays off when locality or sampling leaves few subsets per point; an exact
        # histogram fills its dense rows and is built faster without the listing
        selective = radius is not None or rho < 1.0
        representation = "sparse" if selective and work * rho <= SPARSE_LIMIT else "dense"
    listing = representation == "sparse"

    def run(i_values):
        return _kernel.build_counts(
            ph, q, pd, pw, ttable, order,
            i_values, nbr, n_nbr, adj, radius is not None, _seed_mix(seed), sample_threshold(rho),
            rho < 1.0, expect, listing, int(min(work * rho, SPARSE_LIMIT)) + 64,
        )

    if len(groups) == 1:
        results = [run(groups[0])]
    else:
        with ThreadPoolExecutor(len(groups)) as pool:
            results = list(pool.map(run, groups))
    kept = int(sum(r[2] for r in results))
    if listing:
        codes, sparse = _sparse_from_lists(results, n)
        return TypeHistogram(edges, codes, float(rho), radius, int(seed), parts, kept,
                             sparse=sparse)
    codes, counts = _merge(results, n)
    return TypeHistogram(edges, codes, float(rho), radius, int(seed), parts, kept, dense=counts)


def _sparse_from_lists(results, n: int):
    """Codes (first-seen order) and H in CSC form from the listed subsets, one stored
    value per (row, column) but rows unsorted within a column (``_kernel.listed_csc``; what
    reads H needs no order: the vote kernel, row norms, ``tocsr``, ``toarray``)."""
    sub_codes = np.concatenate([r[3] for r in results])
    labels = np.concatenate([r[4] for r in results])
    codes, indptr, indices, data = _kernel.listed_csc(sub_codes, labels, n)
    h = sp.csc_matrix((data, indices, indptr), shape=(n, 4 * len(codes)))
    h.has_sorted_indices = False
    return codes, h


def sparse_from_lists_numpy(results, n: int):
    """``_sparse_from_lists`` in numpy, codes sorted and H canonical: one sort of all
    (row, column) keys (its check)."""
    sub_codes = np.concatenate([r[3] for r in results])
    labels = np.concatenate([r[4] for r in results])
    codes, inverse = np.unique(sub_codes, return_inverse=True)
    width = 4 * len(codes)
    keys = labels.astype(np.int64) * width + (inverse.reshape(-1, 1) * 4 + np.arange(4))
    keys = np.sort(keys.ravel())
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]]) if len(keys) else keys[:0]
    unique = keys[starts]
    data = np.diff(np.r_[starts, len(keys)]).astype(np.float64)
    rows = unique // max(width, 1)
    indptr = np.searchsorted(rows, np.arange(n + 1)).astype(np.int32)
    h = sp.csr_matrix(((data, (unique - rows * width).astype(np.int32), indptr)),
                      shape=(n, width))
    h.has_canonical_format = True
    return codes, h


def _neighbours(pts: np.ndarray, radius: float | None):
    """Higher-rank neighbours of every point (rank-sorted points), their counts, adjacency."""
    n = len(pts)
    if radius is None:
        nbr = np.arange(n)[:, None] + 1 + np.arange(n)[None, :]  # x+1, ..., n-1 first
        return nbr, n - 1 - np.arange(n), np.zeros((1, 1), np.bool_)
    return _kernel.local_neighbours(np.ascontiguousarray(pts, np.float64), float(radius))


def neighbours_numpy(pts: np.ndarray, radius: float):
    """``_neighbours`` with a radius, in numpy over all pairs (the kernel's check)."""
    n = len(pts)
    d2 = np.sum((pts[:, None, :] - pts[None, :, :]) ** 2, axis=-1)
    adj = d2 <= radius * radius
    later = np.triu(adj, 1)
    n_nbr = later.sum(axis=1)
    rows, cols = np.nonzero(later)  # row-major: each row's neighbours in rank order
    first = np.r_[0, np.cumsum(n_nbr)[:-1]]
    nbr = np.zeros((n, max(int(n_nbr.max()), 1)), np.int64)
    nbr[rows, np.arange(len(rows)) - first[rows]] = cols
    return nbr, n_nbr, adj


def _merge(results, n: int):
    if len(results) == 1:
        return results[0][0], results[0][1]
    all_codes = np.concatenate([r[0] for r in results])
    codes, inverse = np.unique(all_codes, return_inverse=True)
    counts = np.zeros((n, len(codes), 4), np.int32)
    start = 0
    for part_codes, part_counts, *_ in results:
        idx = inverse[start : start + len(part_codes)]
        counts[:, idx] += part_counts  # idx is injective within one worker
        start += len(part_codes)
    return codes, counts


def order_type(points, angles, parts=None) -> int:
    """Type code of one 4-subset (DESIGN section 2), through the same kernel as H."""
    edges = EdgeSet(points, angles)
    if len(edges) != 4:
        raise ValueError(f"order_type needs exactly 4 points, got {len(edges)}")
    return int(type_histogram(edges, parts=parts).codes[0])


def keep_subset_reference(indices, seed: int, rho: float) -> bool:
    """Whether rho-sampling keeps the subset with these original indices (pure Python)."""
    a, b, c, d = sorted(int(i) for i in indices)
    key = a | (b << 16) | (c << 32) | (d << 48)
    mask = (1 << 64) - 1
    x = (key ^ int(_seed_mix(seed))) & mask
    x = (x + 0x9E3779B97F4A7C15) & mask
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & mask
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & mask
    x ^= x >> 31
    return (x >> 11) < int(sample_threshold(rho))
