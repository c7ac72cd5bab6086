"""Tests written against the mutants of ``mavquad/plant.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/plant.py``). References computed here: the continuous axis
polynomials by hand, and the sampled axis by scipy's matrix exponential (ZOH through the
augmented matrix), a shift register of delayed commands written out below, and LAPACK's
``np.poly`` of the resulting closed-loop matrix.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from mavquad.plant import FlownPlant, axis_polynomial_affine

B_AXIS = 40.0
GAINS = [(0.05, 0.02), (0.3, 0.06), (1.0, 0.1)]  # (k_angle, k_rate)


def test_continuous_axis_polynomials_by_hand() -> None:
    c0, m, var = axis_polynomial_affine(B_AXIS, FlownPlant(lag_s=0.0, rate_hz=0.0))
    assert var == "s"
    np.testing.assert_array_equal(c0, [1.0, 0.0, 0.0])  # s^2 + b k_rate s + b k_angle
    np.testing.assert_array_equal(m, [[0, 0], [0, B_AXIS], [B_AXIS, 0]])
    lag = 0.05
    c0, m, var = axis_polynomial_affine(B_AXIS, FlownPlant(lag_s=lag, rate_hz=0.0))
    assert var == "s"
    lam = 1 / lag  # s^2 (s + lam) + lam b (k_rate s + k_angle)
    np.testing.assert_allclose(c0, [1.0, lam, 0.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(m, [[0, 0], [0, 0], [0, lam * B_AXIS], [lam * B_AXIS, 0]],
                               rtol=1e-15)


def _sampled_closed_loop(k_angle: float, k_rate: float, lag_s: float, period_s: float,
                         delay: int) -> np.ndarray:
    """The closed loop of one sampled axis, x = (phi, phi_dot[, torque state]) and the
    ``delay`` commands waiting to take effect; u_k = -(k_angle phi + k_rate phi_dot)."""
    if lag_s:
        lam = 1 / lag_s
        a = np.array([[0, 1, 0], [0, 0, B_AXIS], [0, 0, -lam]], dtype=float)
        b = np.array([[0], [0], [lam]], dtype=float)
    else:
        a = np.array([[0, 1], [0, 0]], dtype=float)
        b = np.array([[0], [B_AXIS]], dtype=float)
    n = a.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = a, b
    e = expm(aug * period_s)  # ZOH: [[Phi, Gamma], [0, 1]]
    phi, gam = e[:n, :n], e[:n, n:]
    k = np.zeros((1, n))
    k[0, :2] = k_angle, k_rate
    if delay == 0:
        return phi - gam @ k
    dim = n + delay
    big = np.zeros((dim, dim))
    big[:n, :n] = phi
    big[:n, n:n + 1] = gam  # the oldest waiting command acts now
    for j in range(delay - 1):  # the queue moves up by one
        big[n + j, n + j + 1] = 1.0
    big[n + delay - 1, :n] = -k[0]  # today's command joins the end of the queue
    return big


@pytest.mark.parametrize("lag_s", [0.0, 0.03])
@pytest.mark.parametrize("delay", [0, 1, 2, 3])
def test_sampled_axis_polynomial_against_expm_and_a_shift_register(lag_s: float,
                                                                   delay: int) -> None:
    plant = FlownPlant(lag_s=lag_s, rate_hz=250.0, delay_periods=delay)
    c0, m, var = axis_polynomial_affine(B_AXIS, plant)
    assert var == "z"
    assert c0.shape == (len(m),)
    assert m.shape[1] == 2
    for ka, kr in GAINS:
        want = np.poly(_sampled_closed_loop(ka, kr, lag_s, 1 / 250.0, delay))
        got = c0 + m @ np.array([ka, kr])
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9)
