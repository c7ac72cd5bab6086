from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, given, settings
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


#: Halvings of the box's width allowed before an example gives up on a stable box.
_HALVINGS = 16


def _stable_box(decay: list[float], damping: list[float], rel: float, sigma: float
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """A box the Kharitonov test calls gamma-stable, or None: the centre is the gains of
    stable poles per axis (a complex pair: real part sigma - ``decay`` 1/s, damping ratio
    ``damping`` < 1), and the relative half-width ``rel`` is halved until the test passes. So
    the box ends near the widest the test accepts, where an unsound test would show."""
    alpha = -sigma + np.array(decay)
    wn = alpha / np.array(damping)
    c = np.empty(6)
    c[0::2], c[1::2] = wn**2 / B, 2.0 * alpha / B  # s^2 + b k_even s + b k_odd per axis
    for _ in range(_HALVINGS):
        lo, hi = c * (1 - rel), c * (1 + rel)
        if kharitonov_test(POLY, lo, hi, sigma=sigma).stable:
            return lo, hi
        rel /= 2
    return None


_DECAY = st.lists(st.floats(0.05, 10.0), min_size=3, max_size=3)
_DAMPING = st.lists(st.floats(0.3, 0.99), min_size=3, max_size=3)  # a complex pair


@settings(max_examples=60, deadline=None)
@given(decay=_DECAY, damping=_DAMPING, rel=st.floats(0.0, 0.6),
       sigma=st.sampled_from([0.0, -1.0, -3.0]), seed=st.integers(0, 99))
def test_never_stable_when_sampling_finds_unstable(decay: list[float], damping: list[float],
                                                   rel: float, sigma: float, seed: int) -> None:
    box = _stable_box(decay, damping, rel, sigma)
    event("reached the assertion" if box is not None else "no stable box")
    if box is None:
        return
    lo, hi = box
    pts = np.vstack([box_vertices(lo, hi), box_samples(lo, hi, 300,
                                                       np.random.default_rng(seed))])
    coeffs = POLY.evaluate(pts)
    roots = [np.roots(row) for row in coeffs]
    worst = max(r.real.max() for r in roots)
    # np.roots is accurate to ~1e-14 x |root|; a member "unstable" by less than that is a
    # marginal member on which floating point cannot rule either way
    tol = 1e-9 * (1.0 + max(np.abs(r).max() for r in roots))
    assert worst < sigma + tol


def test_the_property_reaches_its_assertion_on_most_cases() -> None:
    """The property above is about boxes the test calls stable: drawn as it draws them
    (uniformly here), nearly all of its cases must get one."""
    rng = np.random.default_rng(2024)
    reached = sum(_stable_box(list(rng.uniform(0.05, 10.0, 3)), list(rng.uniform(0.3, 0.99, 3)),
                              float(rng.uniform(0.0, 0.6)), float(rng.choice([0.0, -1.0, -3.0])))
                  is not None for _ in range(200))
    assert reached >= 190, reached
