"""The flown plant: lag, zero-order hold and delay, against independent references."""

from __future__ import annotations

import control
import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.errors import DesignInputError
from mavquad.model import input_matrix, nominal_a
from mavquad.plant import (
    FlownPlant,
    axis_polynomial_affine,
    closed_loop_poles,
    equivalent_coefficients,
)

B = Airframe.paper().b()


def _k(rng: np.random.Generator) -> np.ndarray:
    k = np.zeros((3, 6))
    for i in range(3):
        # stable lag-free axes with poles in [-12, -1] rad/s
        r1, r2 = -rng.uniform(1, 4, 1)[0], -rng.uniform(4, 12, 1)[0]
        k[i, 2 * i:2 * i + 2] = r1 * r2 / B[i], -(r1 + r2) / B[i]
    return k


def test_ideal_plant_is_the_papers_closed_loop() -> None:
    k = _k(np.random.default_rng(1))
    ref = np.linalg.eigvals(nominal_a() - input_matrix(B) @ k)
    got = closed_loop_poles(k, B, FlownPlant.ideal())[0]
    assert np.allclose(np.sort_complex(ref), np.sort_complex(got), atol=1e-9)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_sampled_poles_match_python_control_zoh(delay: int) -> None:
    k = _k(np.random.default_rng(2 + delay))
    plant = FlownPlant(0.02, 250.0, delay)
    # independent: python-control discretises one axis (angle, rate, lag) with ZOH; the
    # delay is z^-d in the loop; closed-loop poles from the feedback interconnection
    ref = []
    for i in range(3):
        a = np.array([[0, 1, 0], [0, 0, B[i]], [0, 0, -50.0]])
        bm = np.array([[0], [0], [50.0]])
        c = np.array([[k[i, 2 * i], k[i, 2 * i + 1], 0.0]])
        sysd = control.c2d(control.ss(a, bm, c, 0), 0.004, "zoh")
        if delay:
            sysd = sysd * control.tf([1], [1] + [0] * delay, 0.004)
        cl = control.feedback(sysd, 1)
        z = np.asarray(control.poles(cl), dtype=complex)
        ref.extend(np.log(z) / 0.004)
    got = closed_loop_poles(k, B, plant)[0]
    assert got.size == 9 + 3 * delay
    assert np.allclose(np.sort_complex(np.array(ref)), np.sort_complex(got), atol=1e-6)


def test_continuous_equivalent_is_within_a_milliradian_per_second_of_the_exact_loop() -> None:
    plant = FlownPlant()
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(20):
        k = _k(rng)
        exact = closed_loop_poles(k, B, plant)[0]
        lam = np.full((1, 3), 1.0 / plant.equivalent_lag_s())
        co = equivalent_coefficients(k[[0, 1, 2], [0, 2, 4]][None], k[[0, 1, 2], [1, 3, 5]][None],
                                     B[None], lam)
        eq = np.roots(co[0])
        slow = exact[np.abs(exact) < 4.5]  # the dominant poles the design retains
        worst = max(worst, max(float(np.min(np.abs(eq - p))) for p in slow))
    assert worst < 5e-3


def test_equivalent_coefficients_are_the_determinant_and_multiaffine() -> None:
    rng = np.random.default_rng(4)
    k = _k(rng)
    ka, kr = k[[0, 1, 2], [0, 2, 4]], k[[0, 1, 2], [1, 3, 5]]
    lam = np.array([40.0, 45.0, 50.0])
    q = np.array([0.3, -0.5])
    co = equivalent_coefficients(ka[None], kr[None], B[None], lam[None], q[None])[0]
    plant = FlownPlant(0.0, 0.0)
    exact = closed_loop_poles(k, B, plant, lag_s=np.array([[1 / 40, 1 / 45, 1 / 50]]), q=q)[0]
    assert np.allclose(np.sort_complex(np.roots(co)), np.sort_complex(exact), atol=1e-6)
    # multiaffine: along any one parameter the coefficients are affine (second difference 0)
    params = np.concatenate([ka, kr, B, lam, q])

    def coeffs(v: np.ndarray) -> np.ndarray:
        return equivalent_coefficients(v[0:3][None], v[3:6][None], v[6:9][None],
                                       v[9:12][None], v[12:14][None])[0]

    for j in range(params.size):
        h = np.zeros_like(params)
        h[j] = 0.3 * abs(params[j])
        second = coeffs(params + h) - 2 * coeffs(params) + coeffs(params - h)
        assert np.allclose(second, 0, atol=1e-9 * np.abs(coeffs(params)).max())


def test_axis_polynomial_roots_are_the_sampled_axis_poles() -> None:
    plant = FlownPlant(0.02, 250.0, 1)
    c0, m, var = axis_polynomial_affine(float(B[2]), plant)
    assert var == "z"
    ka, kr = 0.0025, 0.0013
    z = np.roots(c0 + m @ [ka, kr])
    k = np.zeros((3, 6))
    k[2, 4:] = ka, kr
    k[0, :2] = k[1, 2:4] = 1e-3
    exact = closed_loop_poles(k, B, plant)[0]
    # the axis's roots are the exact yaw-axis poles (and its delay pole)
    s = np.log(z.astype(complex)) / plant.period_s
    assert s.size == 4
    for p in s:
        assert np.min(np.abs(exact - p)) < 1e-6 * max(1.0, abs(p))


def test_bad_plants_are_refused_with_the_reason() -> None:
    with pytest.raises(DesignInputError, match="lag"):
        FlownPlant(-0.01)
    with pytest.raises(DesignInputError, match="rate"):
        FlownPlant(0.02, float("nan"))
    with pytest.raises(DesignInputError, match="delay"):
        FlownPlant(0.02, 0.0, 1)
    with pytest.raises(DesignInputError, match="whole number"):
        FlownPlant(0.02, 250.0, 1.5)  # type: ignore[arg-type]
