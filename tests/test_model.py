from __future__ import annotations

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.errors import DesignInputError, ShapeError
from mavquad.model import (
    UncertaintySet,
    f,
    input_matrix,
    linearise,
    nominal_a,
    physical_gyro_q,
)

A_EQ7 = np.array([[0, 1, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0],
                  [0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0]], dtype=float)


def test_linearisation_reproduces_eq7_eq8(paper_airframe: Airframe) -> None:
    a, b = linearise(paper_airframe)
    np.testing.assert_array_equal(a, A_EQ7)
    np.testing.assert_array_equal(nominal_a(), A_EQ7)
    b1, b2, b3 = paper_airframe.b()
    expected = np.zeros((6, 3))
    expected[1, 0], expected[3, 1], expected[5, 2] = b1, b2, b3
    np.testing.assert_allclose(b, expected, rtol=1e-15)
    np.testing.assert_allclose(input_matrix(paper_airframe.b()), expected, rtol=1e-15)


def test_linearisation_with_gyro_terms(paper_airframe: Airframe) -> None:
    a, _ = linearise(paper_airframe, keep_gyro=True)
    q1, q2 = physical_gyro_q(paper_airframe)
    assert a[1, 3] == pytest.approx(q1, rel=1e-14)
    assert a[3, 1] == pytest.approx(q2, rel=1e-14)
    assert q1 == pytest.approx(6e-5 / 6.12233e-5 * 0.125, rel=1e-14)
    rest = a.copy()
    rest[1, 3] = rest[3, 1] = 0
    np.testing.assert_array_equal(rest, A_EQ7)


def test_f_matches_its_jacobian(paper_airframe: Airframe, rng: np.random.Generator) -> None:
    a, b = linearise(paper_airframe, keep_gyro=True)
    x = 1e-6 * rng.standard_normal(6)
    u = 1e-6 * rng.standard_normal(3)
    # products of states are O(1e-12): the linear model is exact to that order
    np.testing.assert_allclose(f(x, u, paper_airframe), a @ x + b @ u, atol=1e-11)


def test_f_nonlinear_terms(paper_airframe: Airframe) -> None:
    x = np.array([0.0, 0.5, 0.0, 0.2, 0.0, 0.3])
    dx = f(x, np.zeros(3), paper_airframe)
    c = paper_airframe.a_constants()
    om = paper_airframe.omega_r_rad_s
    assert dx[1] == pytest.approx(c["a1"] * 0.2 * 0.3 + c["a2"] * om * 0.2, rel=1e-14)
    assert dx[3] == pytest.approx(c["a3"] * 0.5 * 0.3 + c["a4"] * om * 0.5, rel=1e-14)
    assert dx[5] == pytest.approx(c["a5"] * 0.2 * 0.5, abs=1e-18)


def test_f_rejects_bad_shapes(paper_airframe: Airframe) -> None:
    with pytest.raises(ShapeError, match="x must have shape 6"):
        f(np.zeros(5), np.zeros(3), paper_airframe)


@pytest.mark.parametrize(("model", "pos1", "pos2"), [("paper", (1, 4), (3, 1)),
                                                     ("gyro", (1, 3), (3, 1))])
def test_a_of_q_positions(model: str, pos1: tuple[int, int], pos2: tuple[int, int]) -> None:
    unc = UncertaintySet(model)  # type: ignore[arg-type]
    a = unc.a_of_q([0.25, -0.5])
    expected = A_EQ7.copy()
    expected[pos1] += 0.25
    expected[pos2] += -0.5
    np.testing.assert_array_equal(a, expected)
    batch = unc.a_of_q(np.array([[0.1, 0.2], [0.3, 0.4]]))
    assert batch.shape == (2, 6, 6)
    assert batch[1][pos2] == 0.4


def test_uncertainty_grid_and_vertices() -> None:
    unc = UncertaintySet()
    grid = unc.grid(0.01)
    assert grid.shape == (121 * 121, 2)
    assert grid.min() == pytest.approx(-0.6)
    assert grid.max() == pytest.approx(0.6)
    assert sorted(map(tuple, unc.vertices())) == [(-0.6, -0.6), (-0.6, 0.6), (0.6, -0.6),
                                                  (0.6, 0.6)]


def test_uncertainty_validation() -> None:
    with pytest.raises(DesignInputError, match="unknown uncertainty model 'wind'"):
        UncertaintySet("wind")  # type: ignore[arg-type]
    with pytest.raises(DesignInputError, match="q1 bounds"):
        UncertaintySet("paper", ((1.0, -1.0), (0.0, 0.0)))
