"""Batched closed-loop poles ("pole spreads") over boxes of gains and grids of q.

One call computes the poles of many closed-loop matrices ``A(q) - B K``. Rather than a
6x6 eigenvalue problem per sample, the common sparsity pattern of the batch is split into
strongly connected blocks (the eigenvalues of a block-triangular matrix are those of its
diagonal blocks). Blocks of size 1 and 2 are solved in closed form; blocks
of size 4 get their characteristic polynomial from a sparse Leibniz expansion and their
roots from Ferrari's formulas polished by Newton (members whose backward error is too large
fall back to LAPACK); other blocks go to ``numpy.linalg.eigvals`` at their own size.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import as_matrix
from .charpoly import GainStructure
from .model import UncertaintySet, nominal_a

__all__ = [
    "closed_loop_matrices",
    "batched_poles",
    "pole_spread",
    "box_vertices",
    "box_samples",
    "box_grid",
    "diagonal_blocks",
    "sort_poles",
]

#: Newton steps that polish the closed-form quartic roots.
_NEWTON_POLISH = 1
#: A root is accepted when |p(z)| <= this x sum |c_k||z|^k (a backward-error test);
#: members that fail it are recomputed by LAPACK.
_ROOT_RESIDUAL = 1e-10


def closed_loop_matrices(a: ArrayLike, b_matrix: ArrayLike, k: ArrayLike) -> NDArray[np.float64]:
    """``A - B K`` for a batch; ``a`` is (6, 6) or (m, 6, 6), ``k`` is (3, 6) or (m, 3, 6)."""
    aa = np.asarray(a, dtype=float)
    kk = np.asarray(k, dtype=float)
    bm = as_matrix(b_matrix, "B", (None, None))
    return aa - np.einsum("ij,...jk->...ik", bm, kk)


#: The blocks of each sparsity pattern seen, by its shape and bytes: a design asks for the
#: same few patterns thousands of times, and scipy's graph search was a fifth of its time.
_BLOCKS_SEEN: dict[tuple[tuple[int, ...], bytes], tuple[NDArray[np.intp], ...]] = {}


def diagonal_blocks(pattern: NDArray[np.bool_]) -> list[NDArray[np.intp]]:
    """Index sets of the strongly connected blocks of a square sparsity pattern."""
    mask = np.asarray(pattern, dtype=bool)
    key = (mask.shape, mask.tobytes())
    blocks = _BLOCKS_SEEN.get(key)
    if blocks is None:
        from scipy.sparse import csr_matrix  # here: scipy.sparse costs 0.1 s to import
        from scipy.sparse.csgraph import connected_components

        n, labels = connected_components(csr_matrix(mask.astype(np.int8)), directed=True,
                                         connection="strong")
        blocks = tuple(np.flatnonzero(labels == i) for i in range(n))
        for idx in blocks:
            idx.setflags(write=False)  # shared by every caller
        _BLOCKS_SEEN[key] = blocks
    return list(blocks)


def _quadratic_roots(c1: NDArray[np.float64], c0: NDArray[np.float64]) -> NDArray[np.complex128]:
    """Roots of ``s^2 + c1 s + c0`` (real coefficients), stable formulas, shape (m, 2)."""
    half = -0.5 * c1
    disc = half * half - c0
    out = np.empty((c1.shape[0], 2), dtype=complex)
    cplx = disc < 0
    sq = np.sqrt(np.abs(disc))
    out[:, 0] = np.where(cplx, half + 1j * sq, 0)
    out[:, 1] = np.where(cplx, half - 1j * sq, 0)
    real = ~cplx
    if np.any(real):
        h, s_, c = half[real], sq[real], c0[real]
        big = h + np.where(h >= 0, s_, -s_)
        safe = np.where(big == 0, 1.0, big)
        small = np.where(big == 0, 0.0, c / safe)
        out[real, 0] = big
        out[real, 1] = small
    return out


@lru_cache(maxsize=64)
def _leibniz_terms(pattern_bits: bytes, d: int
                   ) -> tuple[tuple[tuple[int, int, tuple[tuple[int, int], ...]], ...], ...]:
    """Signed non-zero Leibniz terms of every principal minor, per order 1..d.

    Each term is ``(order, sign, ((i, j), ...))``; cached per sparsity pattern.
    """
    pat = np.frombuffer(pattern_bits, dtype=bool).reshape(d, d)
    per_order = []
    for order in range(1, d + 1):
        terms = []
        for subset in itertools.combinations(range(d), order):
            for perm in itertools.permutations(subset):
                pairs = tuple(zip(subset, perm, strict=True))
                if not all(pat[i, j] for i, j in pairs):
                    continue
                inversions = sum(1 for a, b in itertools.combinations(perm, 2) if a > b)
                terms.append((order, -1 if inversions % 2 else 1, pairs))
        per_order.append(tuple(terms))
    return tuple(per_order)


def _charpoly_sparse(blk: NDArray[np.float64], pat: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Monic characteristic polynomial coefficients of (m, d, d) blocks, shape (m, d + 1)."""
    m, d, _ = blk.shape
    coeffs = np.zeros((m, d + 1))
    coeffs[:, 0] = 1.0
    for k, terms in enumerate(_leibniz_terms(np.ascontiguousarray(pat).tobytes(), d), start=1):
        total = np.zeros(m)
        for _order, sign, pairs in terms:
            term = blk[:, pairs[0][0], pairs[0][1]].copy()
            for i, j in pairs[1:]:
                term *= blk[:, i, j]
            if sign > 0:
                total += term
            else:
                total -= term
        coeffs[:, k] = (-1) ** k * total
    return coeffs


def _horner(coeffs: NDArray[np.float64], z: NDArray[np.complex128]) -> NDArray[np.complex128]:
    acc = np.broadcast_to(coeffs[:, :1], z.shape).astype(complex)
    for j in range(1, coeffs.shape[1]):
        acc = acc * z + coeffs[:, j : j + 1]
    return acc


def _cubic_largest_root(a2: NDArray[np.complexfloating], a1: NDArray[np.complexfloating],
                        a0: NDArray[np.complexfloating]) -> NDArray[np.complex128]:
    """The root of largest magnitude of ``t^3 + a2 t^2 + a1 t + a0`` (Cardano, complex)."""
    p = a1 - a2 * a2 / 3.0
    q = 2.0 * a2**3 / 27.0 - a2 * a1 / 3.0 + a0
    sq = np.sqrt(q * q / 4.0 + p**3 / 27.0 + 0j)
    w1, w2 = -q / 2.0 + sq, -q / 2.0 - sq
    cube = np.where(np.abs(w1) >= np.abs(w2), w1, w2) ** (1.0 / 3.0)
    best = np.zeros_like(cube)
    for k in range(3):
        sk = cube * np.exp(2j * np.pi * k / 3.0)
        safe = np.where(sk == 0, 1.0, sk)
        t = np.where(sk == 0, 0.0, sk - p / (3.0 * safe)) - a2 / 3.0
        best = np.where(np.abs(t) > np.abs(best), t, best)
    return np.asarray(best, dtype=complex)


def _quartic_roots(coeffs: NDArray[np.float64]) -> tuple[NDArray[np.complex128], NDArray[np.bool_]]:
    """Roots of monic quartics (m, 5) by Ferrari, polished by Newton; also an accuracy mask."""
    a, b, c, d = (coeffs[:, i] for i in range(1, 5))
    a2 = a * a
    p = b - 3.0 * a2 / 8.0  # depressed quartic y^4 + p y^2 + q y + r, real coefficients
    q = c - a * b / 2.0 + a2 * a / 8.0
    r = d - a * c / 4.0 + a2 * b / 16.0 - 3.0 * a2 * a2 / 256.0
    m = _cubic_largest_root((p + 0j), (p * p - 4.0 * r) / 4.0 + 0j, -q * q / 8.0 + 0j)
    s = np.sqrt(2.0 * m)
    t = np.where(s == 0, 0.0, q / (2.0 * np.where(s == 0, 1.0, s)))
    z = np.empty((coeffs.shape[0], 4), dtype=complex)
    for sign, col in ((1.0, 0), (-1.0, 2)):
        lin, const = sign * s, p / 2.0 + m - sign * t
        disc = np.sqrt(lin * lin - 4.0 * const)
        z[:, col], z[:, col + 1] = (-lin + disc) / 2.0, (-lin - disc) / 2.0
    z -= (a / 4.0)[:, None]
    for _ in range(_NEWTON_POLISH):
        val, der = np.ones_like(z), np.zeros_like(z)
        for j in range(1, 5):
            der = der * z + val
            val = val * z + coeffs[:, j : j + 1]
        nz = der != 0
        z = np.where(nz, z - val / np.where(nz, der, 1.0), z)
    absz = np.abs(z)
    scale = np.zeros_like(absz)
    for j in range(5):
        scale = scale * absz + np.abs(coeffs[:, j : j + 1])
    ok = np.all(np.abs(_horner(coeffs, z)) <= _ROOT_RESIDUAL * scale, axis=1)
    return z, ok & np.all(np.isfinite(z), axis=1)


def _block_roots(blk: NDArray[np.float64], pat: NDArray[np.bool_]) -> NDArray[np.complex128]:
    m, d, _ = blk.shape
    if d == 1:
        return np.asarray(blk[:, 0, :], dtype=complex)
    if d == 2:
        tr = blk[:, 0, 0] + blk[:, 1, 1]
        det = blk[:, 0, 0] * blk[:, 1, 1] - blk[:, 0, 1] * blk[:, 1, 0]
        return _quadratic_roots(-tr, det)
    if d == 4:
        roots, ok = _quartic_roots(_charpoly_sparse(blk, pat))
        if not np.all(ok):
            roots[~ok] = np.linalg.eigvals(blk[~ok])
        return roots
    return np.asarray(np.linalg.eigvals(blk), dtype=complex)


def batched_poles(acl: ArrayLike, *, sort: bool = True) -> NDArray[np.complex128]:
    """Eigenvalues of many square matrices, exploiting their common structure.

    Parameters
    ----------
    acl : array_like, shape (m, n, n) or (n, n)
        Closed-loop matrices, 1/s.
    sort : bool
        Sort each row lexicographically by (real, imaginary).

    Returns
    -------
    numpy.ndarray, shape (m, n) or (n,), complex
        Poles in rad/s.

    Examples
    --------
    >>> batched_poles([[0.0, 1.0], [-8.0, -4.0]]).round(12).tolist()
    [(-2-2j), (-2+2j)]
    """
    arr = np.asarray(acl, dtype=float)
    single = arr.ndim == 2
    batch = arr[None] if single else arr
    if batch.ndim != 3 or batch.shape[1] != batch.shape[2]:
        raise ValueError(f"closed-loop matrices must have shape (m, n, n), got {arr.shape}")
    pattern = np.any(batch != 0, axis=0)
    out = np.empty(batch.shape[:2], dtype=complex)
    col = 0
    for idx in diagonal_blocks(pattern):
        blk = batch[:, idx[:, None], idx[None, :]]
        d = len(idx)
        out[:, col : col + d] = _block_roots(blk, pattern[np.ix_(idx, idx)])
        col += d
    if sort:
        out = sort_poles(out)
    return out[0] if single else out


def sort_poles(poles: ArrayLike) -> NDArray[np.complex128]:
    """Sort each row of poles by real part (ties within 1e-9 relative), then imaginary part.

    The tolerance keeps a conjugate pair in (-, +) imaginary order even when the two real
    parts differ in their last bits. Lexicographic ``numpy.sort`` first, then bubble passes
    that swap neighbours whose real parts tie and whose imaginary parts are out of order.
    """
    p = np.asarray(poles, dtype=complex)
    single = p.ndim == 1
    out = np.sort(np.atleast_2d(p), axis=1)
    tol = 1e-9 * (np.max(np.abs(out), axis=1) + 1e-300)
    n = out.shape[1]
    for _ in range(n - 1):
        swapped = False
        for j in range(n - 1):
            a, b = out[:, j], out[:, j + 1]
            swap = (np.abs(b.real - a.real) <= tol) & (a.imag > b.imag)
            if np.any(swap):
                swapped = True
                tmp = a[swap].copy()
                out[swap, j] = b[swap]
                out[swap, j + 1] = tmp
        if not swapped:
            break
    return out[0] if single else out


_Entries = dict[tuple[int, int], NDArray[np.float64]]


def _structured_blocks(structure: GainStructure, b_matrix: NDArray[np.float64],
                       gains: NDArray[np.float64], uncertainty: UncertaintySet | None,
                       q: NDArray[np.float64] | None) -> tuple[int, NDArray[np.bool_], _Entries]:
    """Structural non-zero entries of ``A(q) - B K`` as (m,) arrays, without dense matrices."""
    a0 = nominal_a()
    m = max(gains.shape[0], 0 if q is None else q.shape[0])
    entries: _Entries = {}

    def add(i: int, j: int, value: NDArray[np.float64] | float) -> None:
        entries[(i, j)] = entries.get((i, j), np.zeros(m)) + value

    for i, j in zip(*np.nonzero(a0), strict=True):
        add(int(i), int(j), float(a0[i, j]))
    if uncertainty is not None and q is not None:
        for k, (i, j) in enumerate(uncertainty.positions):
            add(i, j, np.broadcast_to(q[:, k], (m,)))
    for col, name in enumerate(structure.names):
        r, c = structure.position(name)
        for i in np.flatnonzero(b_matrix[:, r]):
            add(int(i), c, -b_matrix[i, r] * np.broadcast_to(gains[:, col], (m,)))
    pattern = np.zeros(a0.shape, dtype=bool)
    for (i, j), v in entries.items():
        pattern[i, j] = bool(np.any(v != 0))
    return m, pattern, entries


def pole_spread(
    structure: GainStructure,
    b_matrix: ArrayLike,
    gains: ArrayLike,
    uncertainty: UncertaintySet | None = None,
    q: ArrayLike | None = None,
    *,
    sort: bool = True,
) -> NDArray[np.complex128]:
    """Closed-loop poles for every (gain, q) sample, one vectorised computation.

    The closed-loop matrices are never formed densely: their structural non-zero entries
    are computed as arrays, split into strongly connected blocks, and each block solved
    at its own size (see the module docstring).

    Parameters
    ----------
    structure : GainStructure
        Layout of K.
    b_matrix : array_like, shape (6, 3)
        Input matrix B, 1/(kg m).
    gains : array_like, shape (m, n_gains)
        Gain samples in ``structure.names`` order.
    uncertainty : UncertaintySet, optional
        Where q enters A(q); ``None`` uses the nominal A (7).
    q : array_like, shape (m, 2), optional
        q samples (broadcast against the gain samples when one of them has one row).
    sort : bool
        Sort each row with :func:`sort_poles`.

    Returns
    -------
    numpy.ndarray, shape (m, 6), complex
        Poles, rad/s.
    """
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    g = as_matrix(g, "gains", (None, len(structure.names)))
    bm = as_matrix(b_matrix, "B", (6, 3))
    qa = None
    if uncertainty is not None and q is not None:
        qa = as_matrix(np.atleast_2d(np.asarray(q, dtype=float)), "q", (None, 2))
        if g.shape[0] != qa.shape[0] and 1 not in (g.shape[0], qa.shape[0]):
            raise ValueError(f"{g.shape[0]} gain samples but {qa.shape[0]} q samples")
    m, pattern, entries = _structured_blocks(structure, bm, g, uncertainty, qa)
    out = np.empty((m, 6), dtype=complex)
    col = 0
    for idx in diagonal_blocks(pattern):
        d = len(idx)
        blk = np.zeros((m, d, d))
        for a_, i in enumerate(idx):
            for b_, j in enumerate(idx):
                if pattern[i, j]:
                    blk[:, a_, b_] = entries[(int(i), int(j))]
        out[:, col : col + d] = _block_roots(blk, pattern[np.ix_(idx, idx)])
        col += d
    return sort_poles(out) if sort else out


def box_vertices(lo: ArrayLike, hi: ArrayLike) -> NDArray[np.float64]:
    """All 2^n corners of the box [lo, hi] (degenerate axes counted once), shape (v, n)."""
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    axes = [np.unique([a, b]) for a, b in zip(lo_a, hi_a, strict=True)]
    return np.array(list(itertools.product(*axes)), dtype=float).reshape(-1, len(axes))


def box_samples(lo: ArrayLike, hi: ArrayLike, n: int, rng: np.random.Generator
                ) -> NDArray[np.float64]:
    """``n`` uniform random points of the box [lo, hi], shape (n, len(lo))."""
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    return lo_a + (hi_a - lo_a) * rng.random((n, lo_a.size))


def box_grid(lo: ArrayLike, hi: ArrayLike, points_per_axis: int) -> NDArray[np.float64]:
    """A regular grid of the box [lo, hi] with ``points_per_axis`` along each free axis."""
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    axes = [np.array([a]) if a == b else np.linspace(a, b, points_per_axis)
            for a, b in zip(lo_a, hi_a, strict=True)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([m.ravel() for m in mesh])
