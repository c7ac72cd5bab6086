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

import numpy as np
import pytest
from test_mutants import CENTRES, POLY, _gains_of_poles, _kharitonov_stable

from mavquad.kharitonov import box_search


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
