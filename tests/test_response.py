from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from mavquad.airframe import Airframe
from mavquad.audit import PAPER
from mavquad.model import UncertaintySet, input_matrix, linearise, nominal_a
from mavquad.response import PAPER_X0, family_responses, linear_response, nonlinear_response

K23 = np.array(PAPER["K_eq23"], dtype=float)
AF = Airframe.paper()


def test_linear_matches_matrix_exponential() -> None:
    t = np.linspace(0, 3, 301)
    r = linear_response(K23, AF.b(), t)
    acl = nominal_a() - input_matrix(AF.b()) @ K23
    for i in (0, 50, 150, 300):
        np.testing.assert_allclose(r.x[i], expm(acl * t[i]) @ PAPER_X0, atol=1e-9)
    np.testing.assert_allclose(r.u, -(K23 @ r.x.T).T)


def test_nonlinear_tends_to_linear_for_small_states() -> None:
    t = np.linspace(0, 3, 301)
    x0 = 1e-3 * PAPER_X0
    a_gyro, _ = linearise(AF, keep_gyro=True)  # (2) keeps the linear Omega_r terms
    lin = linear_response(K23, AF.b(), t, x0, a_gyro)
    non = nonlinear_response(K23, AF, t, x0)
    assert np.max(np.abs(non.x - lin.x)) < 1e-4 * np.max(np.abs(x0))  # quadratic terms only
    plain = linear_response(K23, AF.b(), t, x0)
    assert np.max(np.abs(non.x - plain.x)) > 1e-3 * np.max(np.abs(x0))
    big = nonlinear_response(K23, AF, t)
    # slowest pole of K (23) is -2.02 rad/s: after 3 s the state is below 1 % of 0.3 rad
    assert np.max(np.abs(big.x[-1])) < 0.01


def test_family_one_response_per_q() -> None:
    unc = UncertaintySet("gyro")
    q = unc.grid(0.6)
    out = family_responses(K23, AF.b(), np.linspace(0, 1, 11), unc, q)
    assert len(out) == 9
    assert not np.allclose(out[0].x, out[-1].x)
