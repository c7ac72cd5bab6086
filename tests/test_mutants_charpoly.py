"""Tests written against the mutants of ``mavquad/charpoly.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/charpoly.py``). References computed here: LAPACK's
characteristic polynomial ``np.poly(A(q) - B K)`` per sample, hand-written sympy
polynomials for the multiaffine check, and the one-line messages the CLI shows users.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from mavquad import charpoly
from mavquad.airframe import Airframe
from mavquad.charpoly import ClosedLoopPolynomial, GainStructure, closed_loop_polynomial
from mavquad.errors import DesignInputError, ShapeError, StructureError
from mavquad.model import UncertaintySet, input_matrix

B = Airframe.paper().b()
PAPER = GainStructure.paper()
GAINS = np.array([0.004, 0.003, 0.002, 0.0015, 0.006, 0.001])


def _lapack(gains: np.ndarray, q: np.ndarray, model: str) -> np.ndarray:
    """det(sI - A(q) + B K) by LAPACK (eigenvalues of the closed loop, then np.poly)."""
    a = UncertaintySet(model).a_of_q(q)  # type: ignore[arg-type]
    return np.poly(a - input_matrix(B) @ PAPER.matrix(gains))


def test_the_laplace_variable_is_a_lazy_module_attribute() -> None:
    assert charpoly.S == sp.Symbol("s")
    with pytest.raises(AttributeError, match=r"^module 'mavquad.charpoly' has no attribute 's'$"):
        getattr(charpoly, "s")  # noqa: B009 - the name is what is tested


@pytest.mark.parametrize("layout", [
    PAPER.layout[:2],  # 2 rows of 6
    (PAPER.layout[0], PAPER.layout[1], PAPER.layout[2][:5]),  # 3 rows, one of 5
])
def test_a_layout_must_be_three_rows_of_six(layout: tuple) -> None:  # type: ignore[type-arg]
    with pytest.raises(StructureError, match=r"^gain layout must be 3 rows of 6 entries$"):
        GainStructure(layout)


@pytest.mark.parametrize(("name", "shown"), [(5, "5"), ("1k", "'1k'")])
def test_a_gain_name_must_be_an_identifier(name: object, shown: str) -> None:
    layout = ((name, None, None, None, None, None),) + PAPER.layout[1:]
    with pytest.raises(StructureError, match=rf"^gain name {shown} is not an identifier$"):
        GainStructure(layout)  # type: ignore[arg-type]


def test_unknown_names_are_listed_with_the_known_ones() -> None:
    with pytest.raises(DesignInputError,
                       match=r"^unknown gain 'k9'; gains are k1, k2, k3, k4, k5, k6$"):
        PAPER.position("k9")
    with pytest.raises(DesignInputError, match=r"^unknown gain 'k9' in fixed gains; gains are "
                                               r"k1, k2, k3, k4, k5, k6$"):
        closed_loop_polynomial(fixed={"k9": 1.0})
    with pytest.raises(DesignInputError, match=r"^unknown uncertainty model 'wind'$"):
        closed_loop_polynomial(uncertainty="wind")
    with pytest.raises(ShapeError, match=r"^b must have shape 3, got 2$"):
        closed_loop_polynomial(b=[1.0, 2.0])


def test_matrix_of_a_batch_and_its_shape_errors() -> None:
    batch = np.vstack([GAINS * (i + 1) for i in range(4)])
    k = PAPER.matrix(batch)
    assert k.shape == (4, 3, 6)
    for i in range(4):  # by hand: (9) places k1..k6 on the block diagonal
        want = np.zeros((3, 6))
        for j, (r, c) in enumerate([(0, 0), (0, 1), (1, 2), (1, 3), (2, 4), (2, 5)]):
            want[r, c] = batch[i, j]
        np.testing.assert_array_equal(k[i], want)
    with pytest.raises(ShapeError, match=r"^gains must have shape nx6, got 1x5$"):
        PAPER.matrix(GAINS[:5])
    with pytest.raises(TypeError):  # a list of complex gains is refused, not made real
        PAPER.matrix([complex(v, 1e-3) for v in GAINS])


def test_gains_of_refuses_any_entry_off_the_layout_and_names_k() -> None:
    k = PAPER.matrix(GAINS)
    k[0, 5] = 1e-12  # tiny, but not the structure: a pitch-rate term in the roll row
    with pytest.raises(StructureError, match=r"^K has non-zero entries outside the gain layout$"):
        PAPER.gains_of(k)
    with pytest.raises(ShapeError, match=r"^K must have shape 3x6, got 6$"):
        PAPER.gains_of(GAINS)


def test_is_multiaffine_on_polynomials_written_by_hand() -> None:
    k1, k2 = sp.symbols("k1 k2", real=True)
    q1 = sp.Symbol("q1", real=True)
    one = sp.Integer(1)
    assert ClosedLoopPolynomial((one, k1 * k2 + q1, k1 * q1), (k1, k2), (q1,)).is_multiaffine()
    assert not ClosedLoopPolynomial((one, k1 + k2, k1 ** 2 * k2), (k1, k2), ()).is_multiaffine()
    assert not ClosedLoopPolynomial((one, k1, k2 * q1 ** 2), (k1, k2), (q1,)).is_multiaffine()
    assert ClosedLoopPolynomial((one, sp.Integer(3)), (), ()).is_multiaffine()  # no variables


def test_evaluate_broadcasts_one_q_over_many_gains_and_one_gain_over_many_q() -> None:
    poly = closed_loop_polynomial(b=B, uncertainty="gyro")
    batch = np.vstack([GAINS * (1 + 0.1 * i) for i in range(3)])
    q = np.array([0.3, -0.2])
    got = poly.evaluate(batch, q)
    assert got.shape == (3, 7)
    for i in range(3):
        np.testing.assert_allclose(got[i], _lapack(batch[i], q, "gyro"), rtol=1e-9, atol=1e-12)
    for n_q in (2, 3):
        qs = np.array([[0.3, -0.2], [-0.5, 0.1], [0.0, 0.6]])[:n_q]
        got = poly.evaluate(GAINS, qs)
        assert got.shape == (n_q, 7)
        for i in range(n_q):
            np.testing.assert_allclose(got[i], _lapack(GAINS, qs[i], "gyro"), rtol=1e-9,
                                       atol=1e-12)


def test_evaluate_refuses_bad_input_in_one_line() -> None:
    poly = closed_loop_polynomial(b=B, uncertainty="paper")
    with pytest.raises(DesignInputError, match=r"^this polynomial depends on q; pass q samples$"):
        poly.evaluate(GAINS)
    with pytest.raises(ShapeError, match=r"^gains must have shape nx6, got 1x5$"):
        poly.evaluate(GAINS[:5], [0.0, 0.0])
    with pytest.raises(ShapeError, match=r"^q must have shape nx2, got 1x3$"):
        poly.evaluate(GAINS, [0.0, 0.0, 0.0])
    with pytest.raises(TypeError):  # lists of complex gains or q are refused, not made real
        poly.evaluate([complex(v, 1e-3) for v in GAINS], [0.0, 0.0])
    with pytest.raises(TypeError):
        poly.evaluate(GAINS, [0.1j, 0.0])
