from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavquad.airframe import Airframe
from mavquad.charpoly import closed_loop_polynomial
from mavquad.errors import DesignInputError
from mavquad.kharitonov import (
    IntervalPolynomial,
    box_search,
    family_interval,
    is_hurwitz,
    kharitonov_polynomials,
    kharitonov_test,
    shift_coefficients,
)
from mavquad.spread import box_samples, box_vertices

B = Airframe.paper().b()
POLY = closed_loop_polynomial(b=B)


@pytest.mark.parametrize(("coeffs", "expected"), [
    ([1, 4, 8], True),
    ([1, 0, 8], False),           # roots on the imaginary axis are not strictly stable
    ([1, -1, 8], False),
    ([1, 6, 11, 6], True),        # (s+1)(s+2)(s+3)
    ([1, 1, 1, 1], False),        # roots at -1 and +-i
    ([1, 2, 3, 4, 5], False),
    (np.poly([-1, -2, -3 + 1j, -3 - 1j, -0.5, -7]).real, True),
    (np.poly([-1, -2, 0.01 + 1j, 0.01 - 1j, -0.5, -7]).real, False),
])
def test_exact_hurwitz(coeffs: list[float], expected: bool) -> None:
    assert is_hurwitz(coeffs) is expected


def test_hurwitz_rejects_zero_polynomial() -> None:
    with pytest.raises(DesignInputError, match="zero polynomial"):
        is_hurwitz([0, 0])


def test_shift_moves_roots(rng: np.random.Generator) -> None:
    roots = rng.standard_normal(6) - 2
    shifted = shift_coefficients(np.poly(roots), -3.0)
    np.testing.assert_allclose(np.sort(np.roots(shifted).real), np.sort(roots + 3.0), atol=1e-8)


def test_four_polynomials_match_eq15() -> None:
    lo = np.array([1, 10, 20, 30, 40, 50, 60], dtype=float)
    hi = lo + 1
    polys = kharitonov_polynomials(IntervalPolynomial(lo, hi))
    # (15) in descending order: s^6, alpha5 .. alpha0 ("-" lower bound, "+" upper bound)
    paper = {"P-": "--++--", "P--": "+--++-", "P++": "++--++", "P+-": "-++--+"}
    want = {name: np.r_[1.0, [lo[i + 1] if c == "-" else hi[i + 1] for i, c in enumerate(p)]]
            for name, p in paper.items()}
    ours = sorted(tuple(v[1:]) for v in polys.values())
    assert ours == sorted(tuple(v[1:]) for v in want.values())


def test_eq16_box_passes() -> None:
    res = kharitonov_test(POLY, [0.0012] * 6, [0.0013] * 6)
    assert res.stable
    assert all(res.hurwitz.values())


def test_interval_is_exact_over_vertices(rng: np.random.Generator) -> None:
    lo = np.array([0.001, 0.002, 0.001, 0.001, 0.002, 0.001])
    hi = lo * 1.3
    iv = family_interval(POLY, lo, hi)
    inner = POLY.evaluate(box_samples(lo, hi, 2000, rng))
    assert np.all(inner >= iv.lo[None, :] - 1e-9 * np.abs(iv.lo))
    assert np.all(inner <= iv.hi[None, :] + 1e-9 * np.abs(iv.hi))
    corners = POLY.evaluate(box_vertices(lo, hi))
    np.testing.assert_allclose(corners.min(axis=0), iv.lo)


def test_box_search_shrinks_and_grows() -> None:
    res = box_search(POLY, [0.00125] * 6, start=0.9)
    assert 0 < res.half_width < 0.9
    assert kharitonov_test(POLY, res.lo, res.hi).stable
    wider = 1.01 * res.half_width
    c = np.full(6, 0.00125)
    assert not kharitonov_test(POLY, c * (1 - wider), c * (1 + wider)).stable
    shrink_only = box_search(POLY, [0.00125] * 6, start=0.9, grow=False)
    assert any(not ok for _, ok in shrink_only.history)


def test_gamma_shifted_test() -> None:
    # (s^2 + 4s + 8) per axis: roots -2 +- 2i; left of -1.9 but not of -2.1
    g = [8 / B[0], 4 / B[0], 8 / B[1], 4 / B[1], 8 / B[2], 4 / B[2]]
    assert kharitonov_test(POLY, g, g, sigma=-1.9).stable
    assert not kharitonov_test(POLY, g, g, sigma=-2.1).stable


@settings(max_examples=60, deadline=None)
@given(centre=st.lists(st.floats(-0.001, 0.01), min_size=6, max_size=6),
       rel=st.floats(0.0, 0.6), sigma=st.sampled_from([0.0, -1.0, -3.0]), seed=st.integers(0, 99))
def test_never_stable_when_sampling_finds_unstable(centre: list[float], rel: float,
                                                   sigma: float, seed: int) -> None:
    c = np.array(centre)
    lo, hi = c - rel * np.abs(c), c + rel * np.abs(c)
    if not kharitonov_test(POLY, lo, hi, sigma=sigma).stable:
        return
    pts = np.vstack([box_vertices(lo, hi), box_samples(lo, hi, 300,
                                                       np.random.default_rng(seed))])
    coeffs = POLY.evaluate(pts)
    roots = [np.roots(row) for row in coeffs]
    worst = max(r.real.max() for r in roots)
    # np.roots is accurate to ~1e-14 x |root|; a member "unstable" by less than that is a
    # marginal member on which floating point cannot rule either way
    tol = 1e-9 * (1.0 + max(np.abs(r).max() for r in roots))
    assert worst < sigma + tol
