"""Interval polynomials, Kharitonov's theorem, overbounding and the box search of Fig. 2.

The closed-loop coefficients (14) are multiaffine in the gains (and in q), so over a box
their exact ranges are attained at the box's vertices; the interval polynomial with those
ranges overbounds the family (13). If its four Kharitonov polynomials are Hurwitz, every
member of the family is; the converse does not hold (the test is conservative).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from math import comb

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .charpoly import ClosedLoopPolynomial
from .errors import DesignInputError, StructureError
from .spread import box_vertices

__all__ = [
    "IntervalPolynomial",
    "KharitonovResult",
    "BoxSearchResult",
    "is_hurwitz",
    "shift_coefficients",
    "kharitonov_polynomials",
    "family_interval",
    "kharitonov_test",
    "box_search",
]

#: Sign pattern of the four Kharitonov polynomials on ascending powers, period 4
#: ("-" takes the lower bound, "+" the upper); K1 is the paper's P^-, (15).
_PATTERNS = {"K1": "--++", "K2": "++--", "K3": "+--+", "K4": "-++-"}


@dataclass(frozen=True)
class IntervalPolynomial:
    """Coefficients in [lo, hi], ordered from the highest power down to ``s^0``."""

    lo: NDArray[np.float64]
    hi: NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.lo.shape != self.hi.shape or self.lo.ndim != 1:
            raise DesignInputError("interval polynomial bounds must be 1-D and of equal length")
        if np.any(self.lo > self.hi):
            raise DesignInputError("interval polynomial has lo > hi in some coefficient")


@dataclass(frozen=True)
class KharitonovResult:
    """Verdict of the Kharitonov test on an interval polynomial."""

    stable: bool
    interval: IntervalPolynomial
    polynomials: dict[str, NDArray[np.float64]]
    hurwitz: dict[str, bool]
    sigma: float


def is_hurwitz(coeffs: ArrayLike) -> bool:
    """Exact Routh-Hurwitz test: are all roots strictly in the open left half plane?

    The float coefficients are converted to exact rationals, so the verdict is exact for
    the numbers given (no rounding in the Routh array).

    Parameters
    ----------
    coeffs : array_like
        Coefficients from the highest power down to ``s^0``; the leading one non-zero.

    Examples
    --------
    >>> is_hurwitz([1, 4, 8]), is_hurwitz([1, -1, 8])
    (True, False)
    """
    c = [Fraction(float(v)) for v in np.asarray(coeffs, dtype=float)]
    while c and c[0] == 0:
        c.pop(0)
    if not c:
        raise DesignInputError("the zero polynomial has no Hurwitz verdict")
    if c[0] < 0:
        c = [-v for v in c]
    n = len(c) - 1
    if n == 0:
        return True
    if any(v <= 0 for v in c):
        return False
    rows = [c[0::2], c[1::2]]
    for _ in range(n - 1):
        top, bot = rows[-2], rows[-1]
        if bot[0] == 0:
            return False
        new = []
        for j in range(len(top) - 1):
            b_next = bot[j + 1] if j + 1 < len(bot) else Fraction(0)
            new.append((bot[0] * top[j + 1] - top[0] * b_next) / bot[0])
        if not new:
            new = [Fraction(0)]
        rows.append(new)
    return all(r[0] > 0 for r in rows)


def shift_coefficients(coeffs: ArrayLike, sigma: float) -> NDArray[np.float64]:
    """Coefficients of ``p(s + sigma)`` from those of ``p(s)`` (descending, last axis).

    Roots move by ``-sigma``: ``p(s + sigma)`` is Hurwitz exactly when every root of ``p``
    has real part below ``sigma``.
    """
    c = np.asarray(coeffs, dtype=float)
    n = c.shape[-1] - 1
    asc = c[..., ::-1]
    out = np.zeros_like(asc)
    for k in range(n + 1):
        for j in range(k, n + 1):
            out[..., k] += asc[..., j] * comb(j, k) * sigma ** (j - k)
    return out[..., ::-1]


def kharitonov_polynomials(interval: IntervalPolynomial) -> dict[str, NDArray[np.float64]]:
    """The four Kharitonov polynomials (descending coefficients) of an interval polynomial."""
    lo_asc, hi_asc = interval.lo[::-1], interval.hi[::-1]
    out = {}
    for name, pat in _PATTERNS.items():
        asc = np.array([lo_asc[i] if pat[i % 4] == "-" else hi_asc[i] for i in range(lo_asc.size)])
        out[name] = asc[::-1]
    return out


def family_interval(poly: ClosedLoopPolynomial, lo: ArrayLike, hi: ArrayLike,
                    q_bounds: ArrayLike | None = None, sigma: float = 0.0
                    ) -> IntervalPolynomial:
    """Exact coefficient ranges of ``p(s + sigma)`` over a box of gains (and of q).

    Parameters
    ----------
    poly : ClosedLoopPolynomial
        Must be multiaffine in its gains and q (checked).
    lo, hi : array_like, shape (n_gains,)
        The gain box.
    q_bounds : array_like, shape (2, 2), optional
        ``[[q1_lo, q1_hi], [q2_lo, q2_hi]]`` when ``poly`` depends on q.
    sigma : float
        Shift of the gamma line; 0 tests plain Hurwitz stability.
    """
    if not poly.is_multiaffine():
        raise StructureError("coefficients are not multiaffine; vertex ranges would not be exact")
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if lo_a.shape != (len(poly.gains),) or hi_a.shape != lo_a.shape:
        raise DesignInputError(f"gain box must have {len(poly.gains)} entries per bound")
    if np.any(lo_a > hi_a):
        bad = int(np.argmax(lo_a > hi_a))
        raise DesignInputError(f"gain box has lo > hi for {poly.gains[bad]}")
    if poly.q:
        if q_bounds is None:
            raise DesignInputError("this polynomial depends on q; pass q_bounds")
        qb = np.asarray(q_bounds, dtype=float)
        verts = box_vertices(np.r_[lo_a, qb[:, 0]], np.r_[hi_a, qb[:, 1]])
        coeffs = poly.evaluate(verts[:, : lo_a.size], verts[:, lo_a.size :])
    else:
        coeffs = poly.evaluate(box_vertices(lo_a, hi_a))
    if sigma != 0.0:
        coeffs = shift_coefficients(coeffs, sigma)
    return IntervalPolynomial(coeffs.min(axis=0), coeffs.max(axis=0))


def kharitonov_test(poly: ClosedLoopPolynomial, lo: ArrayLike, hi: ArrayLike,
                    q_bounds: ArrayLike | None = None, sigma: float = 0.0) -> KharitonovResult:
    """Kharitonov's test of the overbounding interval polynomial of a gain box.

    ``stable`` True means every member of the family has all roots left of ``sigma``
    (sufficient condition); False means the overbounding polynomial fails, which does not
    prove that some member fails.

    Examples
    --------
    >>> from mavquad.charpoly import closed_loop_polynomial
    >>> p = closed_loop_polynomial(b=[3838.4, 3838.4, 2894.6])
    >>> kharitonov_test(p, [0.0012] * 6, [0.0013] * 6).stable
    True
    """
    interval = family_interval(poly, lo, hi, q_bounds, sigma)
    polys = kharitonov_polynomials(interval)
    verdicts = {name: is_hurwitz(c) for name, c in polys.items()}
    return KharitonovResult(all(verdicts.values()), interval, polys, verdicts, sigma)


@dataclass(frozen=True)
class BoxSearchResult:
    """Outcome of the Fig. 2 iteration around a centre."""

    centre: NDArray[np.float64]
    half_width: float
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    iterations: int
    history: tuple[tuple[float, bool], ...]


def box_search(poly: ClosedLoopPolynomial, centre: ArrayLike, *, start: float = 0.5,
               q_bounds: ArrayLike | None = None, sigma: float = 0.0, relative: bool = True,
               grow: bool = True, tol: float = 1e-3, max_iter: int = 60) -> BoxSearchResult:
    """The iterative box search of Fig. 2: shrink until the overbounding polynomial passes.

    Starting from a half-width ``start`` (relative to ``|centre|`` when ``relative``), the
    box is halved until Kharitonov's test passes. With ``grow`` the half-width is then
    bisected between the last failing and the passing value, to ``tol`` relative, which
    reports the largest box of this shape around the centre that passes.

    Returns
    -------
    BoxSearchResult
        ``half_width`` 0 with ``lo == hi == centre`` when even the centre fails.
    """
    c = np.asarray(centre, dtype=float)
    scale = np.abs(c) if relative else np.ones_like(c)

    def passes(w: float) -> bool:
        return kharitonov_test(poly, c - w * scale, c + w * scale, q_bounds, sigma).stable

    history: list[tuple[float, bool]] = []
    w_fail, w_pass = None, None
    w = start
    for _ in range(max_iter):
        ok = passes(w)
        history.append((w, ok))
        if ok:
            w_pass = w
            break
        w_fail = w
        w /= 2.0
    if w_pass is None:
        ok0 = passes(0.0)
        history.append((0.0, ok0))
        return BoxSearchResult(c, 0.0, c.copy(), c.copy(), len(history), tuple(history))
    if grow:
        hi_w = w_fail if w_fail is not None else None
        if hi_w is None:  # passed at the start: double until it fails
            hi_w = w_pass * 2.0
            while len(history) < max_iter:  # at the limit, hi_w stays untested (not recorded)
                ok = passes(hi_w)
                history.append((hi_w, ok))
                if not ok:
                    break
                w_pass, hi_w = hi_w, hi_w * 2.0
        while hi_w - w_pass > tol * hi_w and len(history) < max_iter:
            mid = 0.5 * (w_pass + hi_w)
            ok = passes(mid)
            history.append((mid, ok))
            if ok:
                w_pass = mid
            else:
                hi_w = mid
    return BoxSearchResult(c, w_pass, c - w_pass * scale, c + w_pass * scale, len(history),
                           tuple(history))
