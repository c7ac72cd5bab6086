"""Tests written against the mutants of ``mavquad/axisfit.py`` (#17, ``make mutate
MODULE=mavquad/axisfit.py``). References computed here: the zero-order hold by scipy's
matrix exponential of the augmented matrix, transfer functions by stepping the state
recursion x_{k+1} = Phi x_k + Gamma u_k by hand, the autocorrelation factor from its
textbook (Bartlett-window) sum with ``np.correlate``, and noise-free flights whose truth is
known exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import minimize_scalar

from mavquad.axisfit import (
    LAG_BOUNDS_S,
    AxisFit,
    _acf_inflation,
    _transfer,
    axis_transition,
    fit_axis,
)
from mavquad.errors import DesignInputError


def _zoh(tau_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """[theta, omega, a]' = [[0, 1, 0], [0, 0, 1], [0, 0, -1/tau]] x + inputs: the command
    through the lag (1/tau on a'), an acceleration on omega', a rate on theta'."""
    a = np.array([[0, 1, 0], [0, 0, 1], [0, 0, -1 / tau_s]], dtype=float)
    b = np.array([[0, 0, 1], [0, 1, 0], [1 / tau_s, 0, 0]], dtype=float)
    aug = np.zeros((6, 6))
    aug[:3, :3], aug[:3, 3:] = a * dt_s, b * dt_s
    e = expm(aug)
    return e[:3, :3], e[:3, 3:]


def _closed_loop(values: np.ndarray, n: int, dt: float = 0.004) -> np.ndarray:
    """theta, omega of c = -(g_a theta + g_r omega) by the exact ZOH recursion (expm), from
    values = (tau, g_angle, g_rate, d, theta0, omega0, a0)."""
    tau, ga, gr, d, th0, om0, a0 = values
    phi, gam = _zoh(tau, dt)
    acl = phi - gam[:, :1] @ np.array([[ga, gr, 0.0]])
    x = np.array([th0, om0, a0])
    out = np.empty((n, 2))
    for k in range(n):
        out[k] = x[:2]
        x = acl @ x + gam[:, 1] * d
    return out


@pytest.mark.parametrize(("tau", "dt"), [(0.02, 0.004), (0.1, 0.01), (0.003, 0.004)])
def test_axis_transition_is_the_matrix_exponential(tau: float, dt: float) -> None:
    phi, gam = axis_transition(tau, dt)
    phi_ref, gam_ref = _zoh(tau, dt)
    np.testing.assert_allclose(phi, phi_ref, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(gam, gam_ref, rtol=1e-9, atol=1e-15)


def test_transfer_numerators_are_the_impulse_responses() -> None:
    """c_i (zI - Phi)^-1 g_j in powers of 1/z: its impulse response (``lfilter``) is
    c_i Phi^(k-1) g_j for k >= 1 (0 at k = 0), stepped by hand."""
    from scipy.signal import lfilter

    phi, gam = axis_transition(0.03, 0.004)
    phi = phi - gam[:, :1] @ np.array([[8.0, 4.0, 0.0]])  # a closed loop, not triangular
    cols = np.concatenate([np.eye(3), gam], axis=1)
    den, num = _transfer(phi, cols)
    np.testing.assert_allclose(den, np.poly(phi), rtol=1e-12, atol=1e-14)
    assert num.shape == (2, 6, 4)
    imp = np.zeros(30)
    imp[0] = 1.0
    for j in range(cols.shape[1]):
        x = np.zeros(3)
        want = np.zeros((30, 2))
        u = imp
        for k in range(30):
            want[k] = x[:2]
            x = phi @ x + cols[:, j] * u[k]
        for i in range(2):
            np.testing.assert_allclose(lfilter(num[i, j], den, imp), want[:, i],
                                       rtol=1e-9, atol=1e-12)


def test_the_inflation_factor_is_the_bartlett_sum_of_the_autocorrelation() -> None:
    rng = np.random.default_rng(5)
    for r in (np.cumsum(rng.standard_normal(400)) * 0.1,  # strongly coloured
              (-1.0) ** np.arange(300) + 0.01 * rng.standard_normal(300),  # anti-correlated
              np.cumsum(rng.standard_normal(60))):  # short: only n / 4 = 15 lags
        c = r - r.mean()
        n = c.size
        acf = np.correlate(c, c, "full")[n - 1:] / (c @ c)
        lags = min(25, n // 4)
        want = 1 + 2 * sum((1 - k / 26) * acf[k] for k in range(1, lags + 1))
        assert _acf_inflation(r) == pytest.approx(max(1.0, want), rel=1e-12)
    assert _acf_inflation(np.full(100, 3.0)) == 1.0  # no variance: no inflation
    coloured = np.cumsum(rng.standard_normal(400))
    assert _acf_inflation(coloured) > 5.0


def _flight(tau: float, beta: float, u: np.ndarray, *, d: float = 0.0, q: float = 0.0,
            other: np.ndarray | None = None, kin: np.ndarray | None = None,
            accel: np.ndarray | None = None, x0: tuple[float, float, float] = (0.1, 0.0, 0.0),
            dt: float = 0.004) -> np.ndarray:
    """theta, omega of the axis by the exact ZOH recursion (expm), known command u."""
    phi, gam = _zoh(tau, dt)
    n = u.size
    other = np.zeros(n) if other is None else other
    kin = np.zeros(n) if kin is None else kin
    accel = np.zeros(n) if accel is None else accel
    x = np.array(x0, dtype=float)
    out = np.empty((n, 2))
    for k in range(n):
        out[k] = x[:2]
        x = phi @ x + gam @ np.array([beta * u[k], d + q * other[k] + accel[k], kin[k]])
    return out


def test_known_input_fit_recovers_every_parameter_exactly_without_noise() -> None:
    rng = np.random.default_rng(11)
    n = 1200
    u = np.repeat(rng.choice([-1.0, 1.0], n // 4), 4) * 1e-4
    other = np.sin(np.arange(n) * 0.02) * 0.5
    kin = 0.01 * np.cos(np.arange(n) * 0.05)
    accel = 0.2 * np.sin(np.arange(n) * 0.031)
    y = _flight(0.025, 2894.6, u, d=0.05, q=0.3, other=other, kin=kin, accel=accel,
                x0=(0.1, -0.2, 0.3))
    y = y + 1e-9 * rng.standard_normal(y.shape)  # a floor so the weights stay finite
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u,
                 other_rate_rad_s=other, kin_rate_rad_s=kin, accel_rad_s2=accel, tau0_s=0.05)
    assert isinstance(f, AxisFit)
    assert f.mode == "known_input"
    assert f.names == ("tau_s", "beta", "d", "q", "theta0", "omega0", "a0")
    truth = {"tau_s": 0.025, "beta": 2894.6, "d": 0.05, "q": 0.3, "theta0": 0.1,
             "omega0": -0.2, "a0": 0.3}
    for k, v in truth.items():
        assert f.value(k) == pytest.approx(v, rel=1e-5, abs=1e-7), k
        assert 0 <= f.std(k) < 1e-4 * max(1.0, abs(v)), k
    assert f.samples == n
    assert f.cov.shape == (7, 7)
    np.testing.assert_allclose(f.cov, f.cov.T, rtol=1e-5, atol=1e-30)
    assert f.noise[0] < 1e-8
    assert f.noise[1] < 1e-8
    assert f.inflation >= 1.0
    assert f.snr > 1e3  # the response is 1e6 times the noise floor


def test_segments_share_the_parameters_and_each_has_its_own_initial_state() -> None:
    rng = np.random.default_rng(12)
    u1 = np.repeat(rng.choice([-1.0, 1.0], 150), 4) * 1e-4
    u2 = np.repeat(rng.choice([-1.0, 1.0], 100), 4) * 1e-4
    y = np.vstack([_flight(0.02, 3000.0, u1, x0=(0.1, 0.0, 0.0)),
                   _flight(0.02, 3000.0, u2, x0=(-0.2, 0.3, 0.1))])
    y = y + 1e-9 * rng.standard_normal(y.shape)
    u = np.concatenate([u1, u2])
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u,
                 segment_starts=[u1.size])
    assert f.names == ("tau_s", "beta", "d", "theta0", "omega0", "a0", "theta0_1",
                       "omega0_1", "a0_1")
    for k, v in {"tau_s": 0.02, "beta": 3000.0, "theta0": 0.1, "omega0": 0.0,
                 "theta0_1": -0.2, "omega0_1": 0.3, "a0_1": 0.1}.items():
        assert f.value(k) == pytest.approx(v, rel=1e-5, abs=1e-7), k


def test_state_feedback_fit_from_a_hand_simulated_loop() -> None:
    """c = -(g_a theta + g_r omega) with g = (8, 4): the loop simulated by hand (expm)."""
    y = _closed_loop(np.array([0.02, 8.0, 4.0, 0.02, 0.3, 0.2, 0.0]), 600) \
        + 1e-9 * np.random.default_rng(3).standard_normal((600, 2))
    f = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(7.5, 3.8), tau0_s=0.025)
    assert f.mode == "state_feedback"
    assert f.names[:4] == ("tau_s", "g_angle", "g_rate", "d")
    for k, v in {"tau_s": 0.02, "g_angle": 8.0, "g_rate": 4.0, "d": 0.02}.items():
        assert f.value(k) == pytest.approx(v, rel=1e-5), k


def test_the_lag_search_is_bounded() -> None:
    assert LAG_BOUNDS_S == (5e-4, 0.3)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"angle_rad": np.zeros(49), "rate_rad_s": np.zeros(49)},
     "an axis fit needs at least 50 finite samples, got 49"),
    ({"angle_rad": np.r_[np.zeros(99), np.nan]},
     "an axis fit needs at least 50 finite samples, got 100"),
    ({"dt_s": 0.0}, "sample period must be positive, got 0.0"),
    ({"dt_s": float("inf")}, "sample period must be positive, got inf"),
    ({"mode": "known_input"}, "known_input mode needs the command"),
    ({"mode": "other", "command": np.zeros(100)}, "unknown fit mode 'other'"),
    ({"gains0": None}, "state_feedback mode needs starting gains"),
    ({"command": np.zeros(99)}, "command must be finite with 100 samples, got shape (99,)"),
    ({"other_rate_rad_s": np.r_[np.zeros(99), np.inf]},
     "other rate must be finite with 100 samples, got shape (100,)"),
    ({"kin_rate_rad_s": np.zeros(3)},
     "kinematic rate must be finite with 100 samples, got shape (3,)"),
    ({"accel_rad_s2": np.zeros(3)},
     "known acceleration must be finite with 100 samples, got shape (3,)"),
    ({"segment_starts": [95]}, "segments must lie within the samples, each at least 10 long"),
    ({"segment_starts": [-5]}, "segments must lie within the samples, each at least 10 long"),
    ({"segment_starts": [120]}, "segments must lie within the samples, each at least 10 long"),
    ({"max_nfev": 0}, "max_nfev must be at least 1, got 0"),
])
def test_bad_input_is_refused_in_one_line(kwargs: dict[str, object], message: str) -> None:
    args: dict[str, object] = {"angle_rad": np.zeros(100), "rate_rad_s": np.zeros(100),
                               "dt_s": 0.004, "gains0": (1.0, 1.0)}
    args.update(kwargs)
    if "angle_rad" in kwargs and "rate_rad_s" not in kwargs:
        args["rate_rad_s"] = np.zeros(np.size(kwargs["angle_rad"]))
    with pytest.raises(DesignInputError) as err:
        fit_axis(**args)  # type: ignore[arg-type]
    assert str(err.value) == message


def test_value_and_std_by_name() -> None:
    f = AxisFit("known_input", ("a", "b"), np.array([1.5, -2.0]),
                np.array([[4.0, 0.1], [0.1, -1e-30]]), (0.1, 0.2), 1.0, 100, 3.0)
    assert f.value("b") == -2.0
    assert f.std("a") == 2.0
    assert f.std("b") == 0.0  # a negative rounding residue is not a complex sigma
    assert f.nfev == 0  # the defaults of a fit made by hand
    assert f.converged


def _known_input_data(n: int, seed: int = 21) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.choice([-1.0, 1.0], n // 2 + 1), 2)[:n] * 1e-4
    y = _flight(0.02, 3000.0, u, x0=(0.1, 0.2, 0.0))
    return y + 1e-9 * rng.standard_normal(y.shape), u


def test_the_smallest_accepted_fit_and_segment() -> None:
    """50 samples are enough (49 are refused above); a last segment of exactly 10 samples is
    accepted; a start at -20 lies outside the samples even though the piece is long."""
    y, u = _known_input_data(50)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u)
    assert f.samples == 50
    y, u = _known_input_data(300)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u, segment_starts=[290])
    assert f.names[-3:] == ("theta0_1", "omega0_1", "a0_1")
    with pytest.raises(DesignInputError, match="^segments must lie within the samples"):
        fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u, segment_starts=[-20])


def test_a_coupling_that_never_moved_is_fitted_as_zero() -> None:
    """An all-zero other rate gives q a zero column: it is solved as 0, the rest unharmed."""
    y, u = _known_input_data(600)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u,
                 other_rate_rad_s=np.zeros(600))
    assert f.value("q") == 0.0
    assert f.value("beta") == pytest.approx(3000.0, rel=1e-5)
    assert f.value("tau_s") == pytest.approx(0.02, rel=1e-5)


def test_three_segments_each_with_its_own_initial_state() -> None:
    rng = np.random.default_rng(22)
    parts, us = [], []
    x0s = [(0.1, 0.0, 0.0), (-0.2, 0.3, 0.1), (0.05, -0.4, -0.2)]
    for n, x0 in zip((300, 200, 252), x0s, strict=True):
        u = np.repeat(rng.choice([-1.0, 1.0], n // 4), 4) * 1e-4
        parts.append(_flight(0.02, 3000.0, u, x0=x0))
        us.append(u)
    y = np.vstack(parts) + 1e-9 * rng.standard_normal((752, 2))
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=np.concatenate(us),
                 segment_starts=[300, 500])
    assert f.value("beta") == pytest.approx(3000.0, rel=1e-5)
    for si, x0 in enumerate(x0s):
        sfx = "" if si == 0 else f"_{si}"
        for name, v in zip(("theta0", "omega0", "a0"), x0, strict=True):
            assert f.value(name + sfx) == pytest.approx(v, rel=1e-5, abs=1e-7), name + sfx
    assert f.noise[0] < 1e-8  # the residual of each segment is noise alone
    assert f.noise[1] < 1e-8
    assert f.cov.shape == (12, 12)
    assert np.all(np.diag(f.cov) >= 0)


def test_a_flight_that_never_moved_fits_a_zero_gain() -> None:
    """Angle and rate exactly 0 under a non-zero command: their noise levels are 0 and are
    floored (1e-9, then 1e-12), not divided by: every linear parameter is exactly 0."""
    u = np.repeat(np.random.default_rng(1).choice([-1.0, 1.0], 50), 4) * 1e-4
    f = fit_axis(np.zeros(200), np.zeros(200), 0.004, mode="known_input", command=u)
    assert np.all(np.isfinite(f.values))
    assert f.value("beta") == 0.0
    assert f.value("d") == 0.0
    assert f.noise == (1e-12, 1e-12)


def test_a_starting_lag_outside_the_search_range_is_clipped_into_it() -> None:
    y = _closed_loop(np.array([0.02, 8.0, 4.0, 0.0, 0.3, 0.2, 0.0]), 600) \
        + 1e-9 * np.random.default_rng(3).standard_normal((600, 2))
    f = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(7.5, 3.8), tau0_s=1.0)  # > 0.3 s
    assert f.value("tau_s") == pytest.approx(0.02, rel=1e-4)


def test_sigma_noise_and_snr_are_honest_on_noisy_flights_of_known_truth() -> None:
    """16 known-input flights with white noise of known levels (angle 1e-4 rad, rate 2e-3
    rad/s): the RMS of error / sigma is near 1 for tau, beta and d (a wrong covariance misses
    by a large factor), the noise levels are the ones added, and the SNR is the true rate's
    RMS over the rate noise."""
    rng = np.random.default_rng(31)
    sig_th, sig_om = 1e-4, 2e-3
    truth = {"tau_s": 0.02, "beta": 3000.0, "d": 0.05}
    z: dict[str, list[float]] = {k: [] for k in truth}
    for j in range(16):
        u = np.repeat(rng.choice([-1.0, 1.0], 100), 3) * 1e-4
        clean = _flight(0.02, 3000.0, u, d=0.05, x0=(0.05, 0.1, 0.0))
        y = clean + rng.standard_normal(clean.shape) * [sig_th, sig_om]
        f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u)
        for k, v in truth.items():
            z[k].append((f.value(k) - v) / f.std(k))
        if j == 0:
            assert f.noise[0] == pytest.approx(sig_th, rel=0.15)
            assert f.noise[1] == pytest.approx(sig_om, rel=0.15)
            assert f.inflation == pytest.approx(1.0, abs=0.5)
            want_snr = np.sqrt(np.mean(clean[:, 1] ** 2)) / sig_om
            assert f.snr == pytest.approx(want_snr, rel=0.15)
    for k in truth:
        assert 0.5 < np.sqrt(np.mean(np.square(z[k]))) < 1.6, k


def _bartlett(r: np.ndarray) -> float:
    """The autocorrelation factor 1 + 2 sum (1 - k / 26) rho_k over min(25, n / 4) lags."""
    c = r - r.mean()
    acf = np.correlate(c, c, "full")[c.size - 1:] / (c @ c)
    lags = min(25, c.size // 4)
    return max(1.0, 1 + 2 * sum((1 - k / 26) * acf[k] for k in range(1, lags + 1)))


@pytest.fixture(scope="module")
def coloured_fit() -> tuple[AxisFit, np.ndarray, dict[str, np.ndarray]]:
    """A known-input flight with known inputs on the angle and the rate, AR(1) noise on the
    angle (coloured) and white noise on the rate, fitted once."""
    rng = np.random.default_rng(41)
    n = 400
    u = np.repeat(rng.choice([-1.0, 1.0], n // 4), 4) * 1e-4
    kin = 0.01 * np.cos(np.arange(n) * 0.05)
    accel = 0.3 * np.sin(np.arange(n) * 0.031)
    clean = _flight(0.02, 3000.0, u, d=0.05, kin=kin, accel=accel, x0=(0.05, 0.1, 0.0))
    ar = np.zeros(n)
    e = rng.standard_normal(n) * 1e-4
    for k in range(1, n):
        ar[k] = 0.8 * ar[k - 1] + e[k]
    y = clean + np.column_stack([ar, 0.03 * rng.standard_normal(n)])
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u,
                 kin_rate_rad_s=kin, accel_rad_s2=accel)
    return f, y, {"u": u, "kin": kin, "accel": accel}


def _predict(f: AxisFit, values: np.ndarray, sig: dict[str, np.ndarray]) -> np.ndarray:
    v = dict(zip(f.names, values, strict=True))
    return _flight(v["tau_s"], v["beta"], sig["u"], d=v["d"], kin=sig["kin"],
                   accel=sig["accel"], x0=(v["theta0"], v["omega0"], v["a0"]))


def test_covariance_is_gauss_newton_on_a_jacobian_taken_another_way(
        coloured_fit: tuple[AxisFit, np.ndarray, dict[str, np.ndarray]]) -> None:
    """cov = s^2 x inflation x (J^T J)^-1 with J the weighted outputs' derivatives in the
    physical parameters (tau itself, not log tau), by central differences of the exact ZOH
    recursion (expm) *including* the known inputs, s^2 = RSS / (2n - p), the inflation the
    larger of the two channels' Bartlett sums (here the coloured angle's), and the SNR the
    fitted rate's RMS over the rate noise. Everything at the fit's own values and weights."""
    f, y, sig = coloured_fit
    vals = f.values.copy()
    w = 1.0 / np.array(f.noise)
    pred = _predict(f, vals, sig)
    r = y - pred
    cols = []
    for i, v in enumerate(vals):
        h = 1e-6 * max(abs(v), 1e-3)
        up, dn = vals.copy(), vals.copy()
        up[i] += h
        dn[i] -= h
        cols.append(((_predict(f, up, sig) - _predict(f, dn, sig)) * w).ravel() / (2 * h))
    jac = np.column_stack(cols)
    ew = (r * w).ravel()
    p = vals.size
    s2 = float(ew @ ew) / (ew.size - p)
    infl_angle, infl_rate = _bartlett(r[:, 0]), _bartlett(r[:, 1])
    assert infl_angle > 3.0  # the AR(1) angle noise is coloured
    assert infl_rate < 1.3  # the rate's is white
    assert f.inflation == pytest.approx(max(infl_angle, infl_rate), rel=1e-6)
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)  # (J^T J)^-1 = V S^-2 V^T
    cov = s2 * f.inflation * (vt.T / sv ** 2) @ vt
    # J itself has a condition number near 1.5e7 (beta ~ 3e3 against a0 ~ 1e-3); with its
    # columns scaled to unit norm, ~3e3, so the fit's scaled SVD carries ~3e3 eps of
    # rounding, on every BLAS kernel (the J^T J it inverted before #26 carried ~1e12 eps
    # ~ 1e-4, and missed 1e-3 on some kernels). What is left is the two Jacobians'
    # finite-difference error: 1.2e-6 to 5.5e-6 on sigma over the five OpenBLAS kernels
    # of `make test-kernels`. 1e-4 stands 20 times above that and far below the errors
    # it catches: s^2 with 2n + p instead of 2n - p moves sigma 0.75 %, the lag's
    # difference over 3h instead of 2h 50 %.
    np.testing.assert_allclose(np.sqrt(np.diag(f.cov)), np.sqrt(np.diag(cov)), rtol=1e-4)
    corr = f.cov / np.sqrt(np.outer(np.diag(f.cov), np.diag(f.cov)))
    corr_ref = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    np.testing.assert_allclose(corr, corr_ref, atol=1e-3)
    # the SNR: the fitted (not the measured) rate over the rate noise
    want_snr = np.sqrt(np.mean(pred[:, 1] ** 2)) / f.noise[1]
    assert f.snr == pytest.approx(want_snr, rel=1e-6)
    assert f.snr < 20  # noise large enough that the measured rate's RMS would differ


@pytest.mark.parametrize(("tau_true", "tau_fit"), [(1.0, LAG_BOUNDS_S[1]),
                                                   (2e-4, LAG_BOUNDS_S[0])])
def test_a_lag_outside_the_search_range_is_fitted_at_its_bound(tau_true: float,
                                                             tau_fit: float) -> None:
    """Noise-free known-input flights whose true lag lies beyond the searched range: the
    cost falls towards the truth, so the fit ends on the nearer bound (0.3 s or 5e-4 s),
    not a scan step inside it and not beyond it."""
    rng = np.random.default_rng(7)
    u = np.repeat(rng.choice([-1.0, 1.0], 100), 4) * 1e-4
    y = _flight(tau_true, 3000.0, u, x0=(0.1, 0.0, 0.0))
    y = y + 1e-9 * rng.standard_normal(y.shape)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u)
    assert f.value("tau_s") == pytest.approx(tau_fit, rel=1e-5)


def _stiff_loop(tau_s: float, g_angle: float, g_rate: float) -> np.ndarray:
    """500 samples at 250 Hz of a state-feedback loop simulated by hand (expm), from
    (0.3, 0.2) with d = 0.02, plus 1e-9 noise: angle and rate columns."""
    return _closed_loop(np.array([tau_s, g_angle, g_rate, 0.02, 0.3, 0.2, 0.0]), 500) \
        + 1e-9 * np.random.default_rng(3).standard_normal((500, 2))


def test_state_feedback_fit_of_a_stiff_loop_to_its_noise_floor() -> None:
    """A PX4-like loop (g = 120 1/s^2, 18 1/s, tau 30 ms) simulated by hand (expm), noise
    1e-9, started 15 % off with the default starting lag: every parameter to 1e-7 (what the
    1e-9 floor allows; the loose optimiser settings stop short of it)."""
    y = _stiff_loop(0.03, 120.0, 18.0)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(100.0, 15.0))
    for k, v in {"tau_s": 0.03, "g_angle": 120.0, "g_rate": 18.0, "theta0": 0.3,
                 "omega0": 0.2}.items():
        assert f.value(k) == pytest.approx(v, rel=1e-7), k
    assert f.value("d") == pytest.approx(0.02, rel=2e-6)
    # it stopped on a tolerance (the step's), well inside the budget of 100 per pass
    assert f.converged
    assert 0 < f.nfev <= 2 * 100


def test_the_lag_is_found_from_any_start() -> None:
    """A stiff loop (g = 400 1/s^2, 40 1/s, tau 20 ms) simulated by hand: from the default
    start (20 ms, the signature's) and from the search's top, 0.3 s, the same lag and gains
    (before the first pass's lag scan, the start at 0.3 s ended in another valley, 0.1 or
    more off, and which one depended on the BLAS kernel: #26)."""
    import inspect

    y = _stiff_loop(0.02, 400.0, 40.0)
    for tau0 in (0.02, 0.3, 1.0, 1e-5):
        f = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(340.0, 34.0), tau0_s=tau0)
        assert f.value("tau_s") == pytest.approx(0.02, rel=1e-6), tau0
        assert f.value("g_angle") == pytest.approx(400.0, rel=1e-6), tau0
    assert inspect.signature(fit_axis).parameters["tau0_s"].default == 0.02


def test_a_channel_weighted_zero_leaves_an_initial_state_to_the_minimum_norm() -> None:
    """The variable projection with the angle weighted 0 (rate only), known input: the
    initial angle then never reaches a weighted sample (the open loop's rate does not depend
    on it), so its column is exactly zero, the segment's R singular, and the initial state
    comes from least squares: theta0 the minimum-norm 0, the rest the truth, the residual
    0. (``fit_axis`` itself always weights both channels; only a channel whose second
    differences overflow would give a zero weight.)"""
    from mavquad.axisfit import _Problem

    rng = np.random.default_rng(9)
    u = np.repeat(rng.choice([-1.0, 1.0], 75), 4) * 1e-4
    y = _flight(0.02, 3000.0, u, d=0.05, x0=(0.1, -0.2, 0.3))
    prob = _Problem(y, np.array([0.0, 1.0]), 0.004, "known_input", u, None, None, None,
                    bounds=[(0, 300)])
    lin, res, names = prob.solve(np.array([np.log(0.02)]))
    assert names == ["beta", "d", "theta0", "omega0", "a0"]
    assert lin.shape == (5,)
    np.testing.assert_allclose(lin, [3000.0, 0.05, 0.0, -0.2, 0.3], rtol=1e-8, atol=1e-12)
    assert res.shape == (600,)
    assert np.max(np.abs(res)) < 1e-10


def test_a_flight_without_information_on_the_lag_shows_the_documented_scan() -> None:
    """Angle and rate exactly 0 under a command: every lag fits exactly (all linear
    parameters 0, residual 0), so the cost is 0.0 at every point of the scan. The documented
    search then decides alone: of 15 lags evenly spaced in log over the range the first is
    lowest (the first of ties), Brent refines between it and its right neighbour, 5e-4 s x
    600^(1/14), and on a constant cost ends at that right end (to its tolerance, 1e-7 in
    log tau plus sqrt(eps) relative);
    two passes, each 15 scan evaluations plus Brent's (scipy's bounded Brent on a constant
    over that cell counts them), and both converged."""
    u = np.repeat(np.random.default_rng(1).choice([-1.0, 1.0], 50), 4) * 1e-4
    f = fit_axis(np.zeros(200), np.zeros(200), 0.004, mode="known_input", command=u)
    lo, hi = np.log(5e-4), np.log(0.3)
    right = lo + (hi - lo) / 14
    assert f.value("tau_s") == pytest.approx(5e-4 * 600 ** (1 / 14), rel=1e-6)
    brent = minimize_scalar(lambda _: 0.0, bounds=(lo, right), method="bounded",
                            options={"xatol": 1e-7})
    assert np.exp(brent.x) == pytest.approx(f.value("tau_s"), rel=1e-12)
    assert f.nfev == 2 * (15 + brent.nfev)
    assert f.converged


def test_a_known_input_fit_reports_its_evaluations() -> None:
    """A fit that finds its lag: at least the two scans' 30 evaluations plus Brent's (at
    least one each), converged."""
    y, u = _known_input_data(300)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u)
    assert f.value("tau_s") == pytest.approx(0.02, rel=1e-5)
    assert f.nfev >= 2 * (15 + 1)
    assert f.converged


def _unit_responses(tau_s: float, u: np.ndarray, dt: float = 0.004) -> np.ndarray:
    """(n, 2, 5): theta, omega of the exact ZOH recursion (expm) driven by beta = 1 (the
    command u), d = 1, and from each initial state theta0, omega0, a0 = 1 alone."""
    phi, gam = _zoh(tau_s, dt)
    x = np.zeros((3, 5))
    x[:, 2:] = np.eye(3)
    drive = np.zeros((3, 5))
    out = np.empty((u.size, 2, 5))
    for k in range(u.size):
        out[k] = x[:2]
        drive[:, 0], drive[:, 1] = gam[:, 0] * u[k], gam[:, 1]
        x = phi @ x + drive
    return out


def _first_pass_noise(y: np.ndarray, u: np.ndarray, tau_lo_s: float, tau_hi_s: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The documented first pass computed another way: weights 1 / level with the level
    std(second differences) / sqrt(6) per channel (1e-9 where that is 0), the weighted least
    squares over (beta, d, theta0, omega0, a0) by LAPACK on responses of the exact ZOH
    recursion, the lag by bounded Brent over (tau_lo_s, tau_hi_s). Returns the residual
    RMS per channel (unweighted) and the weights."""
    lvl = np.std(np.diff(y, 2, axis=0), axis=0) / np.sqrt(6.0)
    w = 1 / np.where(lvl > 0, lvl, 1e-9)

    def residual(log_tau: float) -> np.ndarray:
        a = (_unit_responses(np.exp(log_tau), u) * w[None, :, None]).reshape(-1, 5)
        b = (y * w).ravel()
        return b - a @ np.linalg.lstsq(a, b, rcond=None)[0]

    best = minimize_scalar(lambda lt: float(residual(lt) @ residual(lt)),
                           bounds=(np.log(tau_lo_s), np.log(tau_hi_s)), method="bounded",
                           options={"xatol": 1e-10})
    r = residual(best.x).reshape(-1, 2) / w
    return np.sqrt(np.mean(r ** 2, axis=0)), w


def _clean_angle_noisy_rate(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.choice([-1.0, 1.0], 100), 3) * 1e-4
    clean = _flight(0.02, 3000.0, u, d=0.05, x0=(0.05, 0.1, 0.0))
    return clean + rng.standard_normal(clean.shape) * [1e-5, 2e-3], u


@pytest.mark.parametrize("seed", [1, 4])
def test_the_noise_reported_is_the_first_pass_residual_under_second_difference_weights(
        seed: int) -> None:
    """A clean angle (1e-5 rad) beside a noisy rate (2e-3 rad/s), as from an estimator and
    a raw gyro: the angle's first differences are mostly signal, its second mostly noise.
    The reported noise levels, weighted by the first pass's weights, must give the minimal
    weighted cost of the first pass (stationary there, so insensitive to where each search
    stopped: 1e-10 of it apart); each level itself to 1e-5 (it moves to first order with
    the lag: 1e-7 apart)."""
    y, u = _clean_angle_noisy_rate(seed)
    want, w = _first_pass_noise(y, u, 0.01, 0.05)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u)
    got = np.array(f.noise)
    assert np.sum((got * w) ** 2) == pytest.approx(np.sum((want * w) ** 2), rel=1e-8)
    np.testing.assert_allclose(got, want, rtol=1e-5)


def test_a_channel_without_measurable_noise_is_weighted_at_the_1e_9_floor() -> None:
    """The angle logged as zeros beside a noisy rate: the angle's second differences are all
    0, so its level is floored at 1e-9 rad and the first pass follows the angle (its
    residual ~3e-12 rad, the rate's ~0.1 rad/s, far above the rate's 2e-3 of noise: such a
    channel is trusted, not ignored). The lag falls to the range's bottom, searched so."""
    y, u = _clean_angle_noisy_rate(1)
    y[:, 0] = 0.0
    want, _ = _first_pass_noise(y, u, *LAG_BOUNDS_S)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u)
    assert want[0] < 1e-10
    assert want[1] > 0.05
    np.testing.assert_allclose(f.noise, want, rtol=1e-5)


def test_state_feedback_covariance_of_a_stiff_loop_is_gauss_newton_on_physical_parameters(
        ) -> None:
    """A stiff loop (g = 2000 1/s^2, 90 1/s, tau 15 ms: a racing quad's roll) with white
    noise (1e-4 rad, 2e-3 rad/s): sigma of every parameter against s^2 x inflation x
    (J^T J)^-1 with J by central differences (steps 1e-6 relative) of the closed loop
    stepped by hand (expm) in the physical parameters, at the fit's values and weights.
    The normal equations are well conditioned here (J's condition number ~3e5): the two
    agree to 3e-7; a Jacobian step of 1e-5 / |x| (rounding-bound at g = 2000: 5e-9) moves
    the sigmas up to 2e-2."""
    truth = np.array([0.015, 2000.0, 90.0, 0.02, 0.3, 0.2, 0.0])
    y = _closed_loop(truth, 500) + np.random.default_rng(3).standard_normal((500, 2)) * [
        1e-4, 2e-3]
    f = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(1800.0, 99.0))
    assert f.names == ("tau_s", "g_angle", "g_rate", "d", "theta0", "omega0", "a0")
    assert f.converged
    vals = f.values
    w = 1.0 / np.array(f.noise)
    r = y - _closed_loop(vals, 500)
    cols = []
    for i, v in enumerate(vals):
        h = 1e-6 * max(abs(v), 1e-3)
        up, dn = vals.copy(), vals.copy()
        up[i] += h
        dn[i] -= h
        cols.append(((_closed_loop(up, 500) - _closed_loop(dn, 500)) * w).ravel() / (2 * h))
    jac = np.column_stack(cols)
    ew = (r * w).ravel()
    s2 = float(ew @ ew) / (ew.size - vals.size)
    infl = max(_bartlett(r[:, 0]), _bartlett(r[:, 1]))
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    assert sv[0] / sv[-1] < 1e7
    cov = s2 * infl * (vt.T / sv ** 2) @ vt
    np.testing.assert_allclose(np.sqrt(np.diag(f.cov)), np.sqrt(np.diag(cov)), rtol=1.5e-4)
    assert np.all(np.abs(vals[:3] / truth[:3] - 1) < 5 * np.sqrt(np.diag(f.cov))[:3] / truth[:3])


def _runs(f: AxisFit, budget: int) -> int:
    """Least-squares runs of a fit whose every run used up ``budget``: its evaluations less
    the first pass's 15-lag scan, over the budget."""
    runs, rest = divmod(f.nfev - 15, budget)
    assert rest == 0, f.nfev
    return runs


def test_a_pass_that_runs_out_of_evaluations_makes_the_fit_unconverged() -> None:
    """The PX4-like loop (truth 120 1/s^2, 18 1/s, 30 ms) needs about 7 evaluations in its
    first pass: with a budget of 2 each run stops on it, exactly (the first pass's 15-lag
    scan, 2 for each of its one or two starts, 2 for the second pass), short of the truth,
    and says so; with 8 from a start 4x too low, the first pass runs out (about 10 needed)
    and the second, started where it stopped, converges in a few: the truth is reached, but
    the fit is converged only if every pass is."""
    y = _stiff_loop(0.03, 120.0, 18.0)
    short = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(100.0, 15.0), max_nfev=2)
    assert _runs(short, 2) in (2, 3)
    assert not short.converged
    assert abs(short.value("g_angle") / 120.0 - 1) > 1e-4
    late = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(30.0, 5.0), max_nfev=8)
    assert 15 + 8 < late.nfev < 15 + 2 * 8 + 8
    assert not late.converged
    for k, v in {"tau_s": 0.03, "g_angle": 120.0, "g_rate": 18.0}.items():
        assert late.value(k) == pytest.approx(v, rel=1e-7), k
    full = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(30.0, 5.0))
    assert full.converged
    assert full.nfev < 15 + 3 * 100
    one = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(100.0, 15.0), max_nfev=1)  # the least
    assert _runs(one, 1) in (2, 3)
    assert not one.converged
    assert one.value("g_angle") == 100.0  # one evaluation: the start itself


def test_the_default_evaluation_budget_is_100_per_pass() -> None:
    """An axis in a sustained oscillation (20 rad/s, 0.1 rad) is matched by loops whose
    lag's phase cancels their rate damping: a family of near-fits along which the cost is
    nearly flat (searches scaled otherwise end at g_rate 5 or 10 1/s, lags 11 or 23 ms).
    Started from its frequency squared and a rate gain of 0.1 1/s (each gain is scaled by
    its start), the least squares crawls along it and uses up the default budget in every
    run of both passes, exactly 100 each (so did all 27 variants of 19.5-20.5 rad/s, rate gains
    0.05-0.2 and starts +-3 % in ``tools/axisfit_tuning.py``), and says so. The default
    is also the signature's."""
    import inspect

    t = np.arange(100) * 0.004
    y = np.column_stack([np.sin(20.0 * t), 20.0 * np.cos(20.0 * t)]) * 0.1
    y = y + 1e-9 * np.random.default_rng(2).standard_normal(y.shape)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(400.0, 0.1))
    assert _runs(f, 100) in (2, 3)  # every run, from each start, used up 100
    assert not f.converged
    assert inspect.signature(fit_axis).parameters["max_nfev"].default == 100


def test_a_pass_stopped_by_the_gradient_test_is_converged() -> None:
    """A loop sampled at 50 Hz (dt 0.02 s, 100 samples, no noise): the residual vanishes at
    the truth, so the first pass ends on the gradient test (scipy's status 1), not on the
    step's; every parameter to 1e-9 and the fit converged."""
    y = _closed_loop(np.array([0.03, 120.0, 18.0, 0.02, 0.3, 0.2, 0.0]), 100, dt=0.02)
    f = fit_axis(y[:, 0], y[:, 1], 0.02, gains0=(100.0, 15.0))
    for k, v in {"tau_s": 0.03, "g_angle": 120.0, "g_rate": 18.0, "d": 0.02}.items():
        assert f.value(k) == pytest.approx(v, rel=1e-9), k
    assert f.converged
