"""Tests written against the mutants of ``mavquad/kharitonov.py`` that survived its tests
(#17, ``make mutate MODULE=mavquad/kharitonov.py``), beyond those in ``test_mutants.py``.

The box search's result was checked (the largest box that passes, to its tolerance) but not
the search itself, so a search that started elsewhere, shrank by another factor or tested
a width twice returned the same width and survived. Fig. 2 and the docstring say how it
goes: start at ``start`` (0.5 by default), halve until Kharitonov passes, then bisect
between the last failing and the passing width. Every verdict in the history is checked
against Kharitonov's four polynomials judged by Routh, both written out in
``test_mutants.py`` (independent of ``mavquad.kharitonov``).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from test_mutants import (
    CENTRES,
    POLY,
    _axis_product,
    _gains_of_poles,
    _kharitonov_stable,
    _shift,
)

from mavquad.airframe import Airframe
from mavquad.charpoly import ClosedLoopPolynomial
from mavquad.errors import DesignInputError, StructureError
from mavquad.kharitonov import (
    IntervalPolynomial,
    box_search,
    family_interval,
    is_hurwitz,
    kharitonov_polynomials,
    kharitonov_test,
)


def _verdicts_are_kharitonovs(centre: np.ndarray, history: tuple[tuple[float, bool], ...]
                              ) -> None:
    for w, ok in history:
        assert ok == _kharitonov_stable(centre * (1 - w), centre * (1 + w)), w


@pytest.mark.parametrize("name", ["eq16", "paper poles", "mixed"])
def test_box_search_goes_as_fig2_says(name: str) -> None:
    c = CENTRES[name]
    res = box_search(POLY, c)
    h = res.history
    widths = [w for w, _ in h]
    assert h[0][0] == 0.5  # the default start
    n_fail = next(i for i, (_, ok) in enumerate(h) if ok)
    assert n_fail >= 1  # these centres do not pass at 0.5: the search shrinks first
    assert widths[: n_fail + 1] == [0.5 / 2**i for i in range(n_fail + 1)]  # halved
    assert len(set(widths)) == len(widths)  # no width is tested twice
    lo, hi = h[n_fail][0], h[n_fail - 1][0]  # then bisected between pass and fail
    for w, ok in h[n_fail + 1:]:
        assert w == 0.5 * (lo + hi)
        lo, hi = (w, hi) if ok else (lo, w)
    assert hi - lo <= 1e-3 * hi  # the tolerance, relative
    assert res.half_width == lo
    assert res.iterations == len(h)
    np.testing.assert_array_equal(res.centre, c)
    np.testing.assert_allclose(res.lo, c * (1 - lo), rtol=1e-15)
    np.testing.assert_allclose(res.hi, c * (1 + lo), rtol=1e-15)
    _verdicts_are_kharitonovs(c, h)


def test_box_search_that_never_passes_tries_max_iter_widths_then_the_centre() -> None:
    c = _gains_of_poles([(2, 2), (2, 2), (2, 2)])
    c[1] = -c[1]  # roll's rate gain negative: the centre itself is unstable
    res = box_search(POLY, c, max_iter=12)
    assert [w for w, _ in res.history] == [0.5 / 2**i for i in range(12)] + [0.0]
    assert not any(ok for _, ok in res.history)
    full = box_search(POLY, c)  # the default max_iter is 60
    assert len(full.history) == 61
    assert full.history[-2][0] == 0.5 / 2**59


def test_box_search_that_passes_at_its_start_doubles_then_bisects() -> None:
    c = CENTRES["mixed"]
    res = box_search(POLY, c, start=1e-4)
    h = res.history
    assert all(type(w) is float and type(ok) is bool for w, ok in h)
    first_fail = next(i for i, (_, ok) in enumerate(h) if not ok)
    assert first_fail >= 2  # it passes at 1e-4 and at least once more
    assert [w for w, _ in h[: first_fail + 1]] == [1e-4 * 2**i for i in range(first_fail + 1)]
    assert all(ok for _, ok in h[:first_fail])
    assert len({w for w, _ in h}) == len(h)
    lo, hi = h[first_fail - 1][0], h[first_fail][0]
    for w, ok in h[first_fail + 1:]:
        assert w == 0.5 * (lo + hi)
        lo, hi = (w, hi) if ok else (lo, w)
    assert res.half_width == lo
    _verdicts_are_kharitonovs(c, h)


def test_box_search_stops_at_max_iter_and_records_only_what_it_tested() -> None:
    """The doubling used to stop at ``max_iter`` on a width that had passed and record it as
    failing (found through the mutant ``len(history) <= max_iter``; fixed in kharitonov.py)."""
    c = CENTRES["mixed"]
    res = box_search(POLY, c, start=1e-4, max_iter=3)
    assert [w for w, _ in res.history] == [1e-4, 2e-4, 4e-4]
    assert len(res.history) == 3
    _verdicts_are_kharitonovs(c, res.history)
    assert res.half_width == 4e-4  # the largest width it saw pass
    full = box_search(POLY, CENTRES["eq16"])  # shrinks, then bisects: cut that short
    n = len(full.history) - 3
    short = box_search(POLY, CENTRES["eq16"], max_iter=n)
    assert short.history == full.history[:n]
    assert short.half_width == max(w for w, ok in short.history if ok)


def test_box_search_with_a_coarse_tolerance_stops_after_halving() -> None:
    """tol = 0.5: after the halving, pass and fail are exactly a factor 2 apart, which is the
    tolerance itself: no bisection (the loop runs while the gap is larger than tol)."""
    c = CENTRES["eq16"]
    res = box_search(POLY, c, tol=0.5)
    assert [ok for _, ok in res.history][-1] is True
    widths = [w for w, _ in res.history]
    assert widths == [0.5 / 2**i for i in range(len(widths))]


@pytest.mark.parametrize(("coeffs", "expected"), [
    ([5.0], True),  # a non-zero constant has no roots at all
    ([1.0, -2.0], False),  # degree 1: the root +2
    ([2.0, 3.0], True),
    ([1.0, 1.0, 1.0], True),  # a Routh row whose first entry is exactly 1
    ([1.0, 1.0, 2.0, 2.0, 3.0], False),  # positive, but a zero in Routh's first column
    ([-3.0], True),
    ([0.0, 0.0, -2.0], True),  # leading zeros dropped: the constant -2
    ([-1.0, -4.0, -8.0], True),  # -(s^2 + 4 s + 8): the sign of p does not move its roots
    ([-1.0, -6.0, -11.0, -6.0], True),  # -(s + 1)(s + 2)(s + 3)
    ([0.5, 1.0, 1.0], True),  # a leading coefficient below 1: roots -1 +- 1i
    ([0.5, -1.0, 1.0], False),
    ([-0.5, 1.0, 1.0], False),
])
def test_is_hurwitz_constants_and_negative_leading_coefficients(coeffs: list[float],
                                                                expected: bool) -> None:
    assert is_hurwitz(coeffs) is expected
    if len(coeffs) > 1 and coeffs[0] != 0:  # LAPACK agrees: every root strictly left
        assert bool(np.all(np.roots(coeffs).real < 0)) is expected


def test_is_hurwitz_zero_polynomial_message() -> None:
    with pytest.raises(DesignInputError, match=r"^the zero polynomial has no Hurwitz verdict$"):
        is_hurwitz([0.0])


def test_kharitonov_polynomials_by_name() -> None:
    """K1..K4 by the sign patterns on ascending powers (period 4, "-" the lower bound); K1 is
    the paper's P^- of (15) and K2 its P^++."""
    lo = np.array([1.0, 10, 20, 30, 40, 50, 60])  # descending: s^6 .. s^0
    hi = lo + np.array([0.0, 1, 2, 3, 4, 5, 6])
    polys = kharitonov_polynomials(IntervalPolynomial(lo, hi))
    lo_a, hi_a = lo[::-1], hi[::-1]  # ascending: s^0 .. s^6
    pick = {"K1": "LLHH", "K2": "HHLL", "K3": "HLLH", "K4": "LHHL"}
    for name, pat in pick.items():
        asc = [lo_a[i] if pat[i % 4] == "L" else hi_a[i] for i in range(7)]
        assert polys[name].tolist() == asc[::-1], name
    # P^-: alpha0 = 60 and alpha1 = 50 low, alpha2 = 44 and alpha3 = 33 high, then low again
    assert polys["K1"].tolist() == [1, 10, 20, 33, 44, 50, 60]


@pytest.mark.parametrize("sigma", [-0.3, 1.0])
def test_kharitonov_test_result_holds_what_it_judged(sigma: float) -> None:
    c = CENTRES["paper poles"]
    lo, hi = c * 0.9, c * 1.1
    res = kharitonov_test(POLY, lo, hi, sigma=sigma)
    assert res.sigma == sigma
    assert res.stable == _kharitonov_stable(lo, hi, sigma)
    assert set(res.polynomials) == set(res.hurwitz) == {"K1", "K2", "K3", "K4"}
    want = kharitonov_polynomials(res.interval)
    for name, poly in res.polynomials.items():
        assert poly.tolist() == want[name].tolist()
        assert res.hurwitz[name] == is_hurwitz(poly)
    # the interval: coefficient ranges of p(s + sigma) over the 64 vertices, from here
    verts = np.array([_shift(_axis_product(np.where(bits, hi, lo)), sigma)
                      for bits in itertools.product([False, True], repeat=6)])
    np.testing.assert_allclose(res.interval.lo, verts.min(axis=0), rtol=1e-12)
    np.testing.assert_allclose(res.interval.hi, verts.max(axis=0), rtol=1e-12)


def test_family_interval_refuses_a_family_that_is_not_multiaffine() -> None:
    import sympy as sp

    k1, k2 = sp.symbols("k1 k2", real=True)
    square = ClosedLoopPolynomial((sp.Integer(1), k1 + k2, k1**2), (k1, k2), (),
                                  lambda *a: [np.ones_like(a[0]), a[0] + a[1], a[0] ** 2])
    with pytest.raises(StructureError, match=r"^coefficients are not multiaffine; vertex "
                                             r"ranges would not be exact$"):
        family_interval(square, [-1.0, 0.0], [1.0, 1.0])  # k1^2 on [-1, 1]: 0 is inside


def test_family_interval_refusals_name_what_is_wrong() -> None:
    from mavquad.charpoly import closed_loop_polynomial

    g = np.full(6, 0.002)
    with pytest.raises(DesignInputError, match=r"^gain box must have 6 entries per bound$"):
        family_interval(POLY, g[:5], g)
    with pytest.raises(DesignInputError, match=r"^gain box must have 6 entries per bound$"):
        family_interval(POLY, g, g[:5])  # lo is right, hi is not
    lo = g.copy()  # k1 is a point (lo == hi), k3 has lo > hi: the message names k3
    lo[2] = 0.003
    with pytest.raises(DesignInputError, match=r"^gain box has lo > hi for k3$"):
        family_interval(POLY, lo, g)
    gyro = closed_loop_polynomial(b=Airframe.paper().b(), uncertainty="gyro")
    with pytest.raises(DesignInputError, match=r"^this polynomial depends on q; pass q_bounds$"):
        family_interval(gyro, g, g)


def test_interval_polynomial_refuses_bad_bounds() -> None:
    msg = r"^interval polynomial bounds must be 1-D and of equal length$"
    with pytest.raises(DesignInputError, match=msg):
        IntervalPolynomial(np.zeros(3), np.zeros(4))  # both 1-D, lengths differ
    with pytest.raises(DesignInputError, match=msg):
        IntervalPolynomial(np.zeros((2, 2)), np.zeros((2, 2)))  # equal shapes, not 1-D
    with pytest.raises(DesignInputError,
                       match=r"^interval polynomial has lo > hi in some coefficient$"):
        IntervalPolynomial(np.array([1.0, 2.0]), np.array([1.0, 1.5]))
    ok = IntervalPolynomial(np.array([1.0, 2.0]), np.array([1.0, 2.0]))  # points are fine
    assert ok.lo.tolist() == ok.hi.tolist() == [1.0, 2.0]
