from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from mavquad.errors import DesignInputError
from mavquad.identify import identify_poles, match_poles
from mavquad.spread import sort_poles

#: A decoupled closed loop with known poles: -2 +- 2i (axis 1), -3 and -11.4 (axis 2).
ACL = np.zeros((4, 4))
ACL[0, 1] = ACL[2, 3] = 1.0
ACL[1, :2] = [-8.0, -4.0]
ACL[3, 2:] = [-3.0 * 11.4, -(3.0 + 11.4)]
TRUE = sort_poles(np.linalg.eigvals(ACL))
DT = 0.004


def _flight(noise: float, rng: np.random.Generator, seconds: float = 6.0) -> np.ndarray:
    ad = expm(ACL * DT)
    x = [np.array([0.3, 0.0, -0.2, 0.0])]
    for _ in range(int(seconds / DT)):
        x.append(ad @ x[-1])
    xs = np.array(x)
    return xs + noise * rng.standard_normal(xs.shape) * np.array([1, 5, 1, 5])


def test_exact_without_noise(rng: np.random.Generator) -> None:
    ident = identify_poles(_flight(0.0, rng), DT, state_blocks=[(0, 1), (2, 3)], snr=0)
    np.testing.assert_allclose(ident.poles, TRUE, atol=1e-6)


def test_dominant_poles_within_5_percent_under_noise(rng: np.random.Generator) -> None:
    # sensor noise as the simulated vehicle's default: 0.002 rad, 0.01 rad/s
    errs = []
    for _ in range(20):
        ident = identify_poles(_flight(0.002, rng), DT, state_blocks=[(0, 1), (2, 3)])
        matches, _ = match_poles([-2 + 2j, -2 - 2j, -3], ident)
        errs.append([m.error / abs(m.designed) for m in matches])
    mean_err = np.mean(errs, axis=0)
    assert np.all(mean_err < 0.05), mean_err


def test_unbiased_where_least_squares_is_not(rng: np.random.Generator) -> None:
    iv, ls = [], []
    for _ in range(20):
        x = _flight(0.004, rng)
        iv.append(identify_poles(x, DT, state_blocks=[(0, 1), (2, 3)]).poles)
        x0, x1 = x[:-1].T, x[1:].T
        f = x1 @ np.linalg.pinv(x0)
        ls.append(sort_poles(np.log(np.linalg.eigvals(f).astype(complex)) / DT))
    # plain one-step least squares on noisy states is far off; IV is centred on the truth
    bias_ls = np.abs(np.mean(ls, axis=0) - TRUE).max()
    assert bias_ls > 1.0
    iv_mean = np.mean(iv, axis=0)
    for p in (-2 + 2j, -2 - 2j, -3):
        assert np.min(np.abs(iv_mean - p)) < 0.1


def test_sigma_matches_the_spread(rng: np.random.Generator) -> None:
    poles, sigmas = [], []
    for i in range(25):
        ident = identify_poles(_flight(0.002, rng), DT, state_blocks=[(0, 1), (2, 3)], seed=i)
        poles.append(ident.poles)
        sigmas.append(ident.sigma)
    spread = np.sqrt(np.mean(np.abs(np.array(poles) - np.mean(poles, axis=0)) ** 2, axis=0))
    ratio = np.mean(sigmas, axis=0) / spread
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_known_inputs_are_separated(rng: np.random.Generator) -> None:
    # x' = A x + g e with a known decaying input e: F must not absorb it
    a = np.array([[0.0, 1.0], [-8.0, -4.0]])
    g = np.array([0.0, 3.0])
    x = np.array([0.3, 0.0])
    xs, us = [], []
    for k in range(1500):
        e = np.exp(-0.5 * k * DT)
        xs.append(x.copy())
        us.append([e])
        x = x + DT * (a @ x + g * e)
    ident = identify_poles(np.array(xs), DT, inputs=[np.array(us)], snr=0)
    np.testing.assert_allclose(ident.poles, [-2 - 2j, -2 + 2j], atol=0.05)


def test_bad_input() -> None:
    with pytest.raises(DesignInputError, match="sample period"):
        identify_poles(np.zeros((100, 2)), 0.0)
    with pytest.raises(DesignInputError, match="no segment"):
        identify_poles(np.zeros((5, 2)), 0.01)
