from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from mavquad.airframe import Airframe
from mavquad.charpoly import GainStructure, S, closed_loop_polynomial
from mavquad.errors import DesignInputError, StructureError
from mavquad.model import UncertaintySet, input_matrix, nominal_a

b1, b2, b3 = sp.symbols("b1:4", real=True)
k1, k2, k3, k4, k5, k6 = sp.symbols("k1:7", real=True)

#: (12) as printed, one coefficient per power.
EQ12 = [
    1,
    b1 * k2 + b2 * k4 + b3 * k6,
    b1 * k1 + b2 * k3 + b1 * b2 * k2 * k4 + b3 * k5 + b1 * b3 * k2 * k6 + b2 * b3 * k4 * k6,
    b1 * b2 * k2 * k3 + b1 * b2 * k1 * k4 + b1 * b3 * k2 * k5 + b2 * b3 * k4 * k5
    + b1 * b3 * k1 * k6 + b2 * b3 * k3 * k6 + b1 * b2 * b3 * k2 * k4 * k6,
    b1 * b2 * k1 * k3 + b1 * b3 * k1 * k5 + b2 * b3 * k3 * k5 + b1 * b2 * b3 * k2 * k4 * k5
    + b1 * b2 * b3 * k2 * k3 * k6 + b1 * b2 * b3 * k1 * k4 * k6,
    b1 * b2 * b3 * k2 * k3 * k5 + b1 * b2 * b3 * k1 * k4 * k5 + b1 * b2 * b3 * k1 * k3 * k6,
    b1 * b2 * b3 * k1 * k3 * k5,
]


def test_reproduces_eq12_term_by_term() -> None:
    poly = closed_loop_polynomial()
    assert poly.degree == 6
    for ours, printed in zip(poly.coefficients, EQ12, strict=True):
        assert sp.expand(ours - printed) == 0
    assert sp.expand(poly.expr() - sum(c * S ** (6 - i) for i, c in enumerate(EQ12))) == 0


@pytest.mark.parametrize("model", [None, "paper", "gyro"])
def test_numeric_coefficients_match_numpy(model: str | None, rng: np.random.Generator) -> None:
    af = Airframe.paper()
    b = af.b()
    poly = closed_loop_polynomial(b=b, uncertainty=model)
    gains = 0.01 * rng.random((50, 6))
    q = rng.uniform(-0.6, 0.6, (50, 2))
    coeffs = poly.evaluate(gains, q if model else None)
    st = GainStructure.paper()
    unc = UncertaintySet(model or "paper")  # type: ignore[arg-type]
    for i in range(50):
        a = unc.a_of_q(q[i]) if model else nominal_a()
        acl = a - input_matrix(b) @ st.matrix(gains[i])
        np.testing.assert_allclose(coeffs[i], np.poly(acl), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("model", [None, "paper", "gyro"])
def test_coefficients_are_multiaffine(model: str | None) -> None:
    assert closed_loop_polynomial(b=Airframe.paper().b(), uncertainty=model).is_multiaffine()


def test_fixed_gains_are_substituted() -> None:
    poly = closed_loop_polynomial(fixed={"k1": 0.005, "k2": 0.003})
    assert [str(g) for g in poly.gains] == ["k3", "k4", "k5", "k6"]
    assert sp.Symbol("k1", real=True) not in poly.coefficients[-1].free_symbols


def test_custom_structure_and_errors() -> None:
    full = GainStructure(tuple(tuple(f"g{r}{c}" for c in range(6)) for r in range(3)))
    assert len(full.names) == 18
    poly = closed_loop_polynomial(full, b=[1.0, 2.0, 3.0])
    assert poly.degree == 6
    with pytest.raises(StructureError, match="appears twice"):
        GainStructure((("k1", "k1", None, None, None, None),) + GainStructure.paper().layout[1:])
    with pytest.raises(DesignInputError, match="unknown gain 'k9'"):
        closed_loop_polynomial(fixed={"k9": 1.0})


def test_structure_matrix_round_trip() -> None:
    st = GainStructure.paper()
    g = np.arange(1.0, 7.0)
    k = st.matrix(g)
    assert k.shape == (3, 6)
    assert k[1, 3] == 4.0
    np.testing.assert_array_equal(st.gains_of(k), g)
    k[0, 5] = 1.0
    with pytest.raises(StructureError, match="outside the gain layout"):
        st.gains_of(k)
