"""Tests written against the mutants of ``mavquad/spread.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/spread.py``).

Most survivors were in the closed-form root solvers, which ``batched_poles`` hides: a quartic
whose Ferrari roots fail the backward-error test is recomputed by LAPACK, so a broken
solver only costs time there. These tests call the solvers directly and compare with
references computed here: mpmath's ``polyroots`` at 50 digits, ``numpy.polyval`` and
``numpy.poly`` (LAPACK eigenvalues), the quadratic formula in exact rationals, and A - B K
written out as sums.
"""

from __future__ import annotations

import itertools
from fractions import Fraction

import mpmath
import numpy as np
import pytest

from mavquad import spread
from mavquad.airframe import Airframe
from mavquad.charpoly import GainStructure
from mavquad.errors import ShapeError
from mavquad.model import UncertaintySet, input_matrix, nominal_a


# -- references ---------------------------------------------------------------------------
def _mp_roots(coeffs: np.ndarray) -> np.ndarray:
    """All roots of a polynomial (descending, real or complex coefficients), 50 digits."""
    with mpmath.workdps(50):
        roots = mpmath.polyroots([mpmath.mpmathify(complex(c)) for c in coeffs],
                                 maxsteps=400, extraprec=400)
    return np.array([complex(r) for r in roots])


@pytest.fixture(autouse=True)
def _fresh_block_memo(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each test finds its patterns' blocks itself: the memo of ``diagonal_blocks`` is
    process-wide, and under mutmut the parent's memo would hand a mutant the original's
    blocks."""
    monkeypatch.setattr(spread, "_BLOCKS_SEEN", {})


def _match_error(got: np.ndarray, want: np.ndarray) -> float:
    """Largest relative error |got - want| / |want| under the best pairing of the roots."""
    return min(max(abs(g - w) / abs(w) for g, w in zip(perm, want, strict=True))
               for perm in itertools.permutations(got))


def _poly_from_roots(roots: list[complex]) -> np.ndarray:
    return np.real_if_close(np.poly(roots)).astype(float)


# -- _quadratic_roots ---------------------------------------------------------------------
def test_quadratic_double_root_at_zero_is_zero_without_a_warning() -> None:
    # s^2 = 0: big == 0, the one case the guards exist for (warnings are errors here)
    out = spread._quadratic_roots(np.array([0.0]), np.array([0.0]))
    assert out.tolist() == [[0j, 0j]]


def test_quadratic_whose_larger_root_is_exactly_one() -> None:
    # s^2 - 1.5 s + 0.5 = (s - 1)(s - 0.5): big == 1 exactly, small = c0 / big = 0.5
    out = spread._quadratic_roots(np.array([-1.5]), np.array([0.5]))
    assert sorted(out[0].real.tolist()) == [0.5, 1.0]
    assert out[0].imag.tolist() == [0.0, 0.0]


@pytest.mark.parametrize(("c1", "c0"), [(1e8, 1.0), (-1e8, 1.0), (-1.0, 1e-12), (1.0, 1e-12),
                                         (0.3, 1e-14), (-0.3, -1e-14), (2.0, -3.0)])
def test_quadratic_roots_keep_full_relative_accuracy(c1: float, c0: float) -> None:
    """Widely separated real roots: the small one comes from c0 / big, not by cancellation.
    Reference: mpmath at 50 digits on the same double coefficients."""
    out = spread._quadratic_roots(np.array([c1]), np.array([c0]))[0]
    want = _mp_roots(np.array([1.0, c1, c0]))
    assert _match_error(out, want) < 4e-16


def test_quadratic_complex_pairs_against_the_formula() -> None:
    rng = np.random.default_rng(1)
    c1 = rng.uniform(-5, 5, 50)
    c0 = c1 * c1 / 4 + rng.uniform(0.1, 10, 50)  # disc < 0
    out = spread._quadratic_roots(c1, c0)
    for k in range(50):
        w = np.sqrt(c0[k] - c1[k] ** 2 / 4)
        want = np.array([-c1[k] / 2 + 1j * w, -c1[k] / 2 - 1j * w])
        np.testing.assert_allclose(out[k], want, rtol=1e-14, atol=0)


# -- _horner and _charpoly_sparse ----------------------------------------------------------
def test_horner_against_polyval() -> None:
    rng = np.random.default_rng(2)
    coeffs = rng.standard_normal((20, 5))
    z = rng.standard_normal((20, 4)) + 1j * rng.standard_normal((20, 4))
    got = spread._horner(coeffs, z)
    want = np.array([np.polyval(coeffs[i], z[i]) for i in range(20)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("d", [2, 3, 4])
def test_charpoly_sparse_against_lapack(d: int) -> None:
    rng = np.random.default_rng(d)
    pat = rng.random((d, d)) < 0.6
    pat |= np.eye(d, k=1, dtype=bool) | np.eye(d, k=-(d - 1), dtype=bool)  # one cycle
    blk = rng.standard_normal((30, d, d)) * pat
    got = spread._charpoly_sparse(blk, pat)
    assert got.shape == (30, d + 1)
    want = np.array([np.poly(np.linalg.eigvals(b)).real for b in blk])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert np.all(got[:, 0] == 1.0)


def test_charpoly_sparse_of_a_companion_matrix_is_exact() -> None:
    # the companion matrix of s^4 + 2 s^3 - 3 s^2 + 5 s - 7, by hand
    c = [1.0, 2.0, -3.0, 5.0, -7.0]
    comp = np.zeros((4, 4))
    comp[0, :] = [-v for v in c[1:]]
    comp[1:, :-1] = np.eye(3)
    got = spread._charpoly_sparse(comp[None], comp != 0)
    assert got.tolist() == [c]


# -- _cubic_largest_root -------------------------------------------------------------------
def _check_largest_root(a2: complex, a1: complex, a0: complex, got: complex) -> None:
    want = _mp_roots(np.array([1, a2, a1, a0]))
    top = max(abs(w) for w in want)
    scale = max(1.0, top)
    assert min(abs(got - w) for w in want) <= 1e-9 * scale, (got, want)
    assert abs(got) >= top - 1e-9 * scale, (got, want)


def test_cubic_largest_root_on_random_complex_cubics() -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((3, 300)) + 1j * rng.standard_normal((3, 300))
    a *= rng.choice([0.1, 1.0, 10.0], (3, 300))
    got = spread._cubic_largest_root(a[0], a[1], a[2])
    assert got.dtype == complex
    for k in range(300):
        _check_largest_root(a[0, k], a[1, k], a[2, k], got[k])


@pytest.mark.parametrize("coeffs", [
    (0, 0, 1),  # t^3 + 1: p = 0, q > 0, so w2 = 0 and only w1 gives the roots
    (0, 0, -1),  # t^3 - 1: w1 = 1, w2 = 0
    (-3, 3, -2),  # (t - 1)^3 - 1: p = 0, q = -1, w1 = 1 exactly, its cube root 1 exactly
    (0, 0, 0),  # t^3: everything zero, the sk == 0 guard
    (6, 12, 8),  # (t + 2)^3: p = q = 0, the root is -a2 / 3
    (0, 1, 1e6),  # q^2/4 >> p^3/27: w1 = -q/2 + sq cancels, w2 must be used
    (0, 1, -1e6),  # the mirror case: w2 cancels, w1 must be used
    (0, -3, 0),  # three real roots 0, +-sqrt(3): |w1| == |w2|
    (1, -10, 3),  # real roots of mixed size
])
def test_cubic_largest_root_special_cases(coeffs: tuple[float, float, float]) -> None:
    a2, a1, a0 = (np.array([complex(v)]) for v in coeffs)
    got = spread._cubic_largest_root(a2, a1, a0)[0]
    _check_largest_root(*(complex(v) for v in coeffs), got)


# -- _quartic_roots ------------------------------------------------------------------------
def _random_quartic_roots(rng: np.random.Generator) -> list[complex]:
    """Four well-separated roots: two real or complex pairs, magnitudes 0.2-30."""
    roots: list[complex] = []
    while len(roots) < 4:
        mag = 10 ** rng.uniform(-0.7, 1.5)
        if rng.random() < 0.5:
            ang = rng.uniform(0.3, np.pi - 0.3)
            roots += [mag * np.exp(1j * ang), mag * np.exp(-1j * ang)]
        else:
            roots += [mag * rng.choice([-1, 1]), mag * rng.uniform(0.3, 0.7) * rng.choice([-1, 1])]
    return roots


def test_quartic_roots_of_well_separated_quartics() -> None:
    rng = np.random.default_rng(4)
    coeffs = np.array([_poly_from_roots(_random_quartic_roots(rng)) for _ in range(200)])
    z, ok = spread._quartic_roots(coeffs)
    assert ok.all()
    for k in range(200):
        assert _match_error(z[k], _mp_roots(coeffs[k])) < 1e-10


@pytest.mark.parametrize("roots", [
    [-1e3 + 1e3j, -1e3 - 1e3j, -1e-3 + 1e-3j, -1e-3 - 1e-3j],  # Ferrari alone: 7e-6 relative
    [-300, -0.01, -1, -5],  # 8e-10
    [-1e3, -1e-3, -1 + 1j, -1 - 1j],  # 2e-6
])
def test_quartic_newton_step_restores_accuracy(roots: list[complex],
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """Roots of widely different size: Ferrari's formulas lose digits on the small ones and
    the Newton step (``_NEWTON_POLISH``) brings them back. Reference: mpmath."""
    c = _poly_from_roots(roots)
    want = _mp_roots(c)
    z, ok = spread._quartic_roots(c[None])
    assert ok.all()
    assert _match_error(z[0], want) < 1e-10
    monkeypatch.setattr(spread, "_NEWTON_POLISH", 0)  # the case needs the polish:
    z0, ok0 = spread._quartic_roots(c[None])
    assert not ok0.any()
    assert _match_error(z0[0], want) > 1e-2 * _match_error(z[0], want) + 1e-10


@pytest.mark.parametrize("root", [0.0, -1.0, 2.5])
def test_quartic_with_a_fourfold_root(root: float) -> None:
    # (s - root)^4: the depressed quartic is y^4 (s == 0 and t == 0 in Ferrari), exact
    c = _poly_from_roots([root] * 4)
    z, ok = spread._quartic_roots(c[None])
    assert ok.all()
    assert z[0].tolist() == [complex(root)] * 4


def test_quartic_accuracy_mask_is_the_backward_error_test() -> None:
    """``ok`` says: every root z satisfies |p(z)| <= 1e-10 sum |c_k| |z|^k (and is finite).
    Checked here with numpy's polyval at 50 digits on cases far from the threshold: ones that
    pass, and quartics of wide root spread, which fail it after one Newton step."""
    rng = np.random.default_rng(5)
    good = [_poly_from_roots(_random_quartic_roots(rng)) for _ in range(20)]
    bad = [_poly_from_roots(r) for r in ([-1e3, -1.0, -1e-2, -1e-4], [-1e4, -1.0, -1e-2, -1e-4],
                                          [-1e3, -0.1, -1e-3, -1e-5], [-1e5, -1.0, -1e-3, -1e-6])]
    coeffs = np.array(good + bad + [[1.0, 1e200, 0.0, 0.0, 1.0]])  # the last overflows: nan
    with np.errstate(all="ignore"):
        z, ok = spread._quartic_roots(coeffs)
    assert not np.isfinite(z[-1]).any()
    want = []
    for k in range(coeffs.shape[0] - 1):
        with mpmath.workdps(50):
            c = [mpmath.mpf(float(v)) for v in coeffs[k]]
            ratios = []
            for zz in z[k]:
                x = mpmath.mpc(zz.real, zz.imag)
                res = abs(mpmath.polyval(c, x))
                scale = sum(abs(cj) * abs(x) ** (4 - j) for j, cj in enumerate(c))
                ratios.append(float(res / scale))
        assert not 1e-12 < max(ratios) < 1e-8, ratios  # not on the threshold
        want.append(max(ratios) <= 1e-10)
    want.append(False)
    assert ok.tolist() == want
    assert sum(want) == len(good)  # both verdicts occur


# -- closed_loop_matrices ------------------------------------------------------------------
def test_closed_loop_matrices_written_out() -> None:
    rng = np.random.default_rng(6)
    a = rng.standard_normal((5, 6, 6))
    b = rng.standard_normal((6, 3))
    k = rng.standard_normal((5, 3, 6))
    got = spread.closed_loop_matrices(a, b, k)
    for m in range(5):
        for i in range(6):
            for j in range(6):
                want = a[m, i, j] - sum(b[i, r] * k[m, r, j] for r in range(3))
                assert got[m, i, j] == pytest.approx(want, rel=1e-13, abs=1e-13)
    one = spread.closed_loop_matrices(a[0], b, k[0])
    np.testing.assert_allclose(one, got[0], rtol=1e-15, atol=0)


def test_closed_loop_poles_of_the_paper_gains_by_the_quadratic_formula() -> None:
    """A - B K of the decoupled (9): per axis s^2 + b k_rate s + b k_angle (exact rationals)."""
    af = Airframe.paper()
    st = GainStructure.paper()
    g = np.array([0.005, 0.003, 0.003, 0.0014, 0.009, 0.002])
    acl = spread.closed_loop_matrices(nominal_a(), input_matrix(af.b()), st.matrix(g))
    got = np.sort_complex(np.linalg.eigvals(acl))
    want = []
    for i, b in enumerate(af.b()):
        c1, c0 = Fraction(b) * Fraction(g[2 * i + 1]), Fraction(b) * Fraction(g[2 * i])
        disc = float(c1 * c1 / 4 - c0)
        sq = np.sqrt(complex(disc))
        want += [float(-c1 / 2) + sq, float(-c1 / 2) - sq]
    np.testing.assert_allclose(got, np.sort_complex(np.array(want)), rtol=1e-9)


def test_closed_loop_matrices_name_b_in_their_error() -> None:
    with pytest.raises(ShapeError, match=r"^B must have shape nxn, got 6$"):
        spread.closed_loop_matrices(np.zeros((6, 6)), np.zeros(6), np.zeros((3, 6)))


# -- pole_spread and its blocks ------------------------------------------------------------
def _dense_closed_loops(st: GainStructure, b: np.ndarray, g: np.ndarray,
                        unc: UncertaintySet | None, q: np.ndarray | None) -> np.ndarray:
    """A(q) - B K formed densely, entry by entry, for every sample."""
    m = max(g.shape[0], 0 if q is None else q.shape[0])
    out = np.empty((m, 6, 6))
    for s in range(m):
        gs = g[s if g.shape[0] > 1 else 0]
        a = nominal_a().copy()
        if unc is not None and q is not None:
            qs = q[s if q.shape[0] > 1 else 0]
            for kq, (i, j) in enumerate(unc.positions):
                a[i, j] += qs[kq]
        kmat = np.zeros((3, 6))
        for col, name in enumerate(st.names):
            r, c = st.position(name)
            kmat[r, c] += gs[col]
        out[s] = a - b @ kmat
    return out


def _multiset(poles: np.ndarray) -> np.ndarray:
    """Rows sorted by numpy's own complex sort (independent of ``sort_poles``)."""
    return np.sort_complex(np.round(poles, 9))


STRUCTURES = {
    "paper": GainStructure.paper(),
    # a full roll row and cross gains: -B K lands on the q positions (1, 3) and (3, 1) too
    "coupled": GainStructure((("k1", "k2", "k3", "k4", None, None),
                              ("k5", "k6", "k7", "k8", None, None),
                              (None, None, None, None, "k9", "k10"))),
}
BASE = {"paper": [0.005, 0.003, 0.003, 0.0014, 0.009, 0.002],
        "coupled": [0.005, 0.003, 0.0004, 0.0002, 0.0003, 0.0001, 0.003, 0.0014, 0.009, 0.002]}


@pytest.mark.parametrize("name", sorted(STRUCTURES))
@pytest.mark.parametrize("model", ["paper", "gyro", None])
@pytest.mark.parametrize(("n_gain", "n_q"), [(7, 7), (1, 7), (7, 1), (1, 1)])
def test_pole_spread_against_dense_lapack(name: str, model: str | None, n_gain: int,
                                          n_q: int) -> None:
    """Every (gain, q) sample against LAPACK's eigenvalues of A(q) - B K formed densely."""
    rng = np.random.default_rng(7)
    st = STRUCTURES[name]
    b = input_matrix(Airframe.paper().b())
    g = np.array(BASE[name]) * (1 + 0.3 * rng.standard_normal((n_gain, len(st.names))))
    unc = None if model is None else UncertaintySet(model)  # type: ignore[arg-type]
    q = rng.uniform(-0.6, 0.6, (n_q, 2))
    got = spread.pole_spread(st, b, g, unc, q)
    want = np.linalg.eigvals(_dense_closed_loops(st, b, g, unc, None if unc is None else q))
    m = n_gain if unc is None else max(n_gain, n_q)  # without a model q is not used
    assert got.shape == want.shape == (m, 6)
    np.testing.assert_allclose(_multiset(got), _multiset(want), rtol=0, atol=1e-7)


def test_pole_spread_without_q_and_with_a_model_but_no_q() -> None:
    st, b = GainStructure.paper(), input_matrix(Airframe.paper().b())
    g = np.array([BASE["paper"], [0.004, 0.002, 0.004, 0.002, 0.008, 0.003]])
    want = np.linalg.eigvals(_dense_closed_loops(st, b, g, None, None))
    for got in (spread.pole_spread(st, b, g), spread.pole_spread(st, b, g, UncertaintySet("gyro")),
                spread.pole_spread(st, b, g, None, [[0.3, -0.2]] * 5)):
        assert got.shape == (2, 6)
        np.testing.assert_allclose(_multiset(got), _multiset(want), rtol=0, atol=1e-7)
    one = spread.pole_spread(st, b, BASE["paper"])  # one row of gains, as a 1-D list
    assert one.shape == (1, 6)
    assert spread.pole_spread(st, b, np.zeros((0, 6))).shape == (0, 6)


def test_pole_spread_sorts_by_default() -> None:
    st, b = GainStructure.paper(), input_matrix(Airframe.paper().b())
    g = np.array(BASE["paper"]) * np.array([[1.0], [1.3], [0.7]])
    got = spread.pole_spread(st, b, g, UncertaintySet("gyro"), [[0.2, -0.4]])
    raw = spread.pole_spread(st, b, g, UncertaintySet("gyro"), [[0.2, -0.4]], sort=False)
    np.testing.assert_allclose(_multiset(got), _multiset(raw), atol=1e-12)
    for row in got:  # real parts ascending; a conjugate pair (-, +)
        assert np.all(np.diff(row.real) >= -1e-9 * np.max(np.abs(row)))
        for x, y in itertools.pairwise(row):
            if abs(x.real - y.real) <= 1e-9 * np.max(np.abs(row)):
                assert x.imag <= y.imag


def test_pole_spread_unsorted_keeps_the_axes_in_block_order() -> None:
    """``sort=False``: the poles as the diagonal blocks give them; for the decoupled (9)
    those are roll, pitch and yaw's quadratics s^2 + b k_rate s + b k_angle, in that order."""
    af, st = Airframe.paper(), GainStructure.paper()
    g = np.array([[0.9 / 3838.4, 60 / 3838.4, 40 / 3838.4, 4 / 3838.4, 1 / 2894.6, 5 / 2894.6]])
    raw = spread.pole_spread(st, input_matrix(af.b()), g, sort=False)[0]
    for i, b in enumerate(af.b()):
        c1, c0 = b * g[0, 2 * i + 1], b * g[0, 2 * i]
        sq = np.sqrt(complex(c1 * c1 / 4 - c0))
        np.testing.assert_allclose(np.sort_complex(raw[2 * i:2 * i + 2]),
                                   np.sort_complex([-c1 / 2 - sq, -c1 / 2 + sq]), rtol=1e-9)
    assert not np.array_equal(raw, spread.sort_poles(raw))  # this input is not sorted already


def test_pole_spread_refuses_with_one_line_messages() -> None:
    st, b = GainStructure.paper(), input_matrix(Airframe.paper().b())
    unc = UncertaintySet("gyro")
    g3 = np.array([BASE["paper"]] * 3)
    with pytest.raises(ValueError, match=r"^3 gain samples but 4 q samples$"):
        spread.pole_spread(st, b, g3, unc, np.zeros((4, 2)))
    with pytest.raises(ShapeError, match=r"^gains must have shape nx6, got 1x5$"):
        spread.pole_spread(st, b, [BASE["paper"][:5]])
    with pytest.raises(ShapeError, match=r"^B must have shape 6x3, got 6x2$"):
        spread.pole_spread(st, b[:, :2], g3)
    with pytest.raises(ShapeError, match=r"^q must have shape nx2, got 3x3$"):
        spread.pole_spread(st, b, g3, unc, np.zeros((3, 3)))
    assert spread.pole_spread(st, b, g3, unc, np.zeros((3, 2))).shape == (3, 6)


# -- batched_poles -------------------------------------------------------------------------
def test_batched_poles_falls_back_to_lapack_for_the_members_that_need_it() -> None:
    """Companion matrices of quartics: well-separated ones (Ferrari passes) mixed with wide
    root spreads (Ferrari fails its backward-error test): every member against mpmath."""
    rng = np.random.default_rng(8)
    roots = [_random_quartic_roots(rng) for _ in range(6)]
    roots[1] = [-1e3, -1.0, -1e-2, -1e-4]
    roots[4] = [-1e5, -1.0, -1e-3, -1e-6]
    coeffs = np.array([_poly_from_roots(r) for r in roots])
    _, ok = spread._quartic_roots(coeffs)
    assert ok.tolist() == [True, False, True, True, False, True]
    comp = np.zeros((6, 4, 4))
    comp[:, 0, :] = -coeffs[:, 1:]
    comp[:, 1:, :-1] = np.eye(3)
    got = spread.batched_poles(comp)
    for k in range(6):
        assert _match_error(got[k], _mp_roots(coeffs[k])) < 1e-8


def test_batched_poles_refuses_what_is_not_a_stack_of_square_matrices() -> None:
    with pytest.raises(ValueError, match=r"^closed-loop matrices must have shape \(m, n, n\), "
                                         r"got \(2, 3, 4\)$"):
        spread.batched_poles(np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match=r"^closed-loop matrices must have shape \(m, n, n\), "
                                         r"got \(3,\)$"):
        spread.batched_poles(np.zeros(3))


# -- sort_poles ----------------------------------------------------------------------------
def test_sort_poles_returns_complex_for_real_input() -> None:
    out = spread.sort_poles([3, -1, 2])
    assert out.dtype == np.complex128
    assert out.tolist() == [-1, 2, 3]


def test_sort_poles_tolerance_is_relative_to_each_row() -> None:
    rows = np.array([
        [-100 - 1e-8 + 5j, -100 - 5j, -300, -400],  # 1e-10 relative: a tie, so (-, +)
        [-1 - 1e-7 + 1j, -1 - 1j, -1000, -2000],  # 1e-10 of the row's 2000: a tie too
        [-1e-3 - 1e-10 + 1e-3j, -1e-3 - 1e-3j, -2e-3, -3e-3],  # 3e-8 relative: no tie
    ])
    out = spread.sort_poles(rows)
    assert out[0].tolist() == [-400, -300, -100 - 5j, -100 - 1e-8 + 5j]
    assert out[1].tolist() == [-2000, -1000, -1 - 1j, -1 - 1e-7 + 1j]
    assert out[2].tolist() == [-3e-3, -2e-3, -1e-3 - 1e-10 + 1e-3j, -1e-3 - 1e-3j]
    alone = spread.sort_poles(rows[1:2, :2])  # without the big poles in its row: no tie
    assert alone[0].tolist() == [-1 - 1e-7 + 1j, -1 - 1j]
    # exactly 1e-9 of the largest magnitude apart (1e-9 * 1e9 == 1.0 in doubles): a tie
    edge = spread.sort_poles(np.array([-1e9, -3 + 1j, -2 - 1j]))
    assert edge.tolist() == [-1e9, -2 - 1j, -3 + 1j]


def test_sort_poles_orders_a_run_of_ties_that_needs_every_pass() -> None:
    """Real parts within the tolerance but increasing while the imaginary parts decrease:
    bubble passes must run until nothing moves (n - 1 passes for a run of n)."""
    run = np.array([-1 - 4e-12 + 4j, -1 - 3e-12 + 3j, -1 - 2e-12 + 2j, -1 - 1e-12 + 1j, -1 + 0j])
    out = spread.sort_poles(run)
    assert out.imag.tolist() == [0, 1, 2, 3, 4]
    same_imag = np.array([-1 - 1e-12 + 1j, -1 + 1j])  # a tie in both: the order is kept
    assert spread.sort_poles(same_imag).tolist() == same_imag.tolist()


# -- box helpers ---------------------------------------------------------------------------
def test_box_vertices_refuses_bounds_of_different_lengths() -> None:
    with pytest.raises(ValueError, match="shorter|longer"):
        spread.box_vertices([0, 1], [1])
    v = spread.box_vertices([0, 1, 2], [1, 1, 3])
    assert sorted(map(tuple, v.tolist())) == [(0, 1, 2), (0, 1, 3), (1, 1, 2), (1, 1, 3)]


def test_box_grid_values_and_a_degenerate_integer_box() -> None:
    with pytest.raises(ValueError, match="shorter|longer"):
        spread.box_grid([0, 1], [1], 3)
    # the first axis varies slowest (itertools.product's order), so a caller can reshape
    # the grid to (n, n, ...) per free axis
    two = spread.box_grid([0, 10, 5], [1, 12, 5], 3)
    want = list(itertools.product([0, 0.5, 1], [10, 11, 12], [5]))
    assert [tuple(r) for r in two.tolist()] == want
    g = spread.box_grid([0, 0], [1, 0], 5)
    assert g.tolist() == [[0, 0], [0.25, 0], [0.5, 0], [0.75, 0], [1, 0]]
    d = spread.box_grid([1, 2], [1, 2], 3)
    assert d.dtype == np.float64
    assert d.tolist() == [[1.0, 2.0]]


def test_box_samples_fill_the_box_uniformly() -> None:
    lo, hi = np.array([-2.0, 1.0, 5.0]), np.array([3.0, 1.5, 5.0])
    s = spread.box_samples(lo, hi, 20000, np.random.default_rng(9))
    assert s.shape == (20000, 3)
    assert np.all(s >= lo)
    assert np.all(s <= hi)
    width = hi - lo
    # uniform: mean at the midpoint (5 sigma of the mean = 5 * width / sqrt(12 * 20000))
    assert np.all(np.abs(s.mean(axis=0) - (lo + hi) / 2) <= 5 * width / np.sqrt(12 * 20000))
    assert np.all(s.min(axis=0) <= lo + 1e-3 * width)
    assert np.all(s.max(axis=0) >= hi - 1e-3 * width)


def test_quartic_whose_resolvent_root_is_exactly_one_half() -> None:
    """s^4 + s = s (s + 1)(s^2 - s + 1): p = r = 0, q = 1, the resolvent m^3 - 1/8 has the
    root m = 1/2 exactly, so Ferrari's s = sqrt(2 m) is exactly 1 (and t = q / 2s = 1/2)."""
    z, ok = spread._quartic_roots(np.array([[1.0, 0.0, 0.0, 1.0, 0.0]]))
    assert ok.all()
    want = np.array([0.0, -1.0, 0.5 + 0.5j * np.sqrt(3), 0.5 - 0.5j * np.sqrt(3)])
    assert max(min(abs(g - w) for g in z[0]) for w in want) < 1e-15


def test_diagonal_blocks_are_remembered_per_pattern_and_shared_read_only() -> None:
    """The blocks of a pattern are computed once (a design asks for the same few patterns
    thousands of times) and handed out read-only; each caller gets its own list; the memo is
    keyed by the pattern's shape and entries. References by hand: a 2-cycle and a lone state,
    and the 3 x 3 identity."""
    from mavquad import spread

    p = np.array([[1, 1, 0], [1, 1, 0], [0, 1, 1]], dtype=bool)  # 0 <-> 1, 1 -> 2
    first = spread.diagonal_blocks(p)
    assert sorted(sorted(b.tolist()) for b in first) == [[0, 1], [2]]
    assert ((3, 3), p.tobytes()) in spread._BLOCKS_SEEN
    again = spread.diagonal_blocks(p.copy())
    assert all(a is b for a, b in zip(first, again, strict=True))  # from the memo
    assert again is not first
    again.pop()
    assert len(spread.diagonal_blocks(p)) == 2  # the memo is not the caller's list
    with pytest.raises(ValueError, match="read-only"):
        first[0][0] = 5
    # any non-zero entry is structural, as numpy's truth values say (0.5 too)
    assert [b.tolist() for b in spread.diagonal_blocks(0.5 * p)] == [b.tolist() for b in first]
    eye = np.eye(3, dtype=bool)
    assert sorted(sorted(b.tolist()) for b in spread.diagonal_blocks(eye)) == [[0], [1], [2]]
    assert ((3, 3), eye.tobytes()) in spread._BLOCKS_SEEN
