"""Tests for ``mavquad/flownid.py`` written for its first mutation run (#17, ``make mutate
MODULE=mavquad/flownid.py``). References computed here: the Euler-rate kinematics by solving
the body-rate map omega = W(phi, theta) [phi', theta', psi'] with LAPACK, a flight of the
sampled 9-state plant stepped by hand (scipy's expm for the hold), and its poles as the
eigenvalues of that loop's transition matrix mapped by log(z) / T.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from mavquad.errors import DesignInputError
from mavquad.flownid import _match, euler_excess, identify_flown, regress_gains

DT = 0.004
B = np.array([3838.4, 3838.4, 2894.6])
TAU = np.array([0.02, 0.025, 0.03])
Q = (0.3, -0.2)  # roll rate gets q1 * pitch rate, pitch rate gets q2 * roll rate ("gyro")
INERTIA = (0.0082, 0.0095, 0.0149)  # distinct: every rate product is non-zero


def _euler_rates(x: np.ndarray) -> np.ndarray:
    """[phi', theta', psi'] from body rates: solve [p, q, r] = W [phi', theta', psi']."""
    out = np.empty((x.shape[0], 3))
    for k, (phi, p, th, q, _psi, r) in enumerate(x):
        w = np.array([[1, 0, -np.sin(th)],
                      [0, np.cos(phi), np.sin(phi) * np.cos(th)],
                      [0, -np.sin(phi), np.cos(phi) * np.cos(th)]])
        out[k] = np.linalg.solve(w, [p, q, r])
    return out


def test_euler_excess_is_the_kinematics_minus_the_body_rates() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(-0.8, 0.8, (50, 6))
    x[:, 2] = rng.uniform(-1.2, 1.2, 50)  # theta, away from +-pi/2
    want = _euler_rates(x) - x[:, [1, 3, 5]]
    np.testing.assert_allclose(euler_excess(x), want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_euler_excess_is_clamped_at_gimbal_lock(side: float) -> None:
    """At theta = pi/2 (+ or - a hair) cos(theta) is replaced by +-1e-6 with its sign: with
    phi = 0 and only r = 1e-3, phi' - p = tan(theta) r = r / cos and psi' - r = r / cos - r."""
    th = np.pi / 2 + side * 1e-12
    x = np.array([[0.0, 0.0, th, 0.0, 0.0, 1e-3]])
    c = np.copysign(1e-6, np.cos(th))
    got = euler_excess(x)[0]
    assert got[0] == pytest.approx(np.sin(th) / c * 1e-3, rel=1e-12)
    assert got[1] == 0.0
    assert got[2] == pytest.approx(1e-3 / c - 1e-3, rel=1e-12)
    assert abs(got[0]) == pytest.approx(1000.0, rel=1e-9)


def test_regress_gains_recovers_k_and_measures_what_is_not_linear() -> None:
    rng = np.random.default_rng(2)
    x = rng.standard_normal((200, 6))
    k = rng.standard_normal((3, 6))
    u = -x @ k.T
    got, rel = regress_gains(x, u)
    np.testing.assert_allclose(got, k, rtol=1e-10, atol=1e-12)
    assert rel < 1e-12
    # a residual orthogonal to every state column is left untouched by least squares
    # (commands of a real airframe are ~1e-4 N: an RMS far below 1 is divided by, too)
    for scale in (1.0, 1e-4):
        v = np.zeros((200, 3))
        v[17, 1] = 0.5 * scale
        v[:, 2] = rng.standard_normal(200) * 0.1 * scale
        r = v - x @ np.linalg.pinv(x) @ v
        got, rel = regress_gains(x, u * scale + r)
        np.testing.assert_allclose(got, k * scale, rtol=1e-9, atol=1e-10 * scale)
        rms = np.sqrt(np.mean((u * scale + r) ** 2, axis=0))
        assert rel == pytest.approx(float(np.max(np.max(np.abs(r), axis=0) / rms)), rel=1e-9)
    # an axis that never commanded anything: its RMS 0 is taken as 1 (no 0 / 0)
    k0 = k.copy()
    k0[0] = 0.0
    got, rel = regress_gains(x, -x @ k0.T)
    np.testing.assert_allclose(got, k0, atol=1e-12)
    assert rel < 1e-12


def test_match_follows_the_reference_greedily_each_taken_once() -> None:
    ref = np.array([-1 + 1j, -1 - 1j, -5.0, -5.05])
    new = np.array([-5.2, -1.01 - 1j, -5.01, -0.99 + 1.01j])
    # -5.05 is nearest to -5.01, but -5.0 took it first: it gets -5.2
    np.testing.assert_array_equal(_match(ref, new), [-0.99 + 1.01j, -1.01 - 1j, -5.01, -5.2])


def _hand_loop(k: np.ndarray, coupled: bool = True, tau: np.ndarray = TAU
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, Gamma of the 9-state plant [phi, p, theta, q, psi, r, a_r, a_p, a_y] with lag
    TAU, input gains B and (``coupled``) the gyroscopic q in A; Gamma's columns: the 3
    commands (N), then 3 accelerations on the rates and 3 rates on the angles (held inputs).
    The poles returned are always those of the coupled loop."""
    a = np.zeros((9, 9))
    bm = np.zeros((9, 9))
    for i in range(3):
        a[2 * i, 2 * i + 1] = 1.0
        a[2 * i + 1, 6 + i] = B[i]
        a[6 + i, 6 + i] = -1 / tau[i]
        bm[6 + i, i] = 1 / tau[i]
        bm[2 * i + 1, 3 + i] = 1.0
        bm[2 * i, 6 + i] = 1.0
    def zoh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        aug = np.zeros((18, 18))
        aug[:9, :9], aug[:9, 9:] = a * DT, bm * DT
        e = expm(aug)
        return e[:9, :9], e[:9, 9:]

    ac = a.copy()
    ac[1, 3], ac[3, 1] = Q
    kfull = np.zeros((3, 9))
    kfull[:, :6] = k
    phc, gac = zoh(ac)
    z = np.linalg.eigvals(phc - gac[:, :3] @ kfull).astype(complex)
    phi, gam = (phc, gac) if coupled else zoh(a)
    return phi, gam, np.log(z) / DT


def _fly(k: np.ndarray, n: int, x0: np.ndarray, excitation: np.ndarray | None,
         rigid: bool = True, tau: np.ndarray = TAU) -> tuple[np.ndarray, np.ndarray]:
    """States and commands: u = -K x + excitation, held; the gyroscopic coupling, the rigid
    body's rate products and the Euler-rate excess enter as inputs held over each period
    (what the fit models)."""
    phi, gam, _ = _hand_loop(k, coupled=False, tau=tau)
    x = np.concatenate([x0, np.zeros(3)])
    xs, us = np.empty((n, 6)), np.empty((n, 3))
    ixx, iyy, izz = INERTIA
    for j in range(n):
        s = x[:6]
        u = -k @ s + (0 if excitation is None else excitation[j])
        p, q, r = s[1], s[3], s[5]
        on = 1.0 if rigid else 0.0  # without the rigid body's rate products
        acc = [-on * (izz - iyy) * q * r / ixx + Q[0] * q,
               -on * (ixx - izz) * p * r / iyy + Q[1] * p, -on * (iyy - ixx) * p * q / izz]
        kin = _euler_rates(s[None])[0] - s[[1, 3, 5]]
        xs[j], us[j] = s, u
        x = phi @ x + gam @ np.concatenate([u, acc, kin])
    return xs, us


def _gains() -> np.ndarray:
    k = np.zeros((3, 6))
    for i, (w, z) in enumerate([(3.0, 0.7), (3.2, 0.8), (2.5, 0.9)]):
        k[i, 2 * i:2 * i + 2] = w * w / B[i], 2 * z * w / B[i]
    return k


def test_known_input_identification_of_a_hand_flown_plant() -> None:
    rng = np.random.default_rng(4)
    k = _gains()
    n = 1500
    exc = np.repeat(rng.choice([-1.0, 1.0], (n // 5, 3)), 5, axis=0) * 2e-4
    xs, us = _fly(k, n, np.array([0.1, -0.2, -0.1, 0.3, 0.05, 0.2]), exc)
    xs = xs + 1e-10 * rng.standard_normal(xs.shape)
    kap, rel = regress_gains(xs, us - exc)
    assert rel < 1e-6
    ident = identify_flown(xs, DT, mode="known_input", command=us, k_applied=kap,
                           inertia_kg_m2=INERTIA)
    _, _, want = _hand_loop(k)
    assert ident.poles.shape == (9,)
    for p in want:
        assert np.min(np.abs(ident.poles - p)) < 1e-4 * max(1.0, abs(p))
    assert ident.mode == "known_input"
    assert ident.dt_s == DT
    assert ident.samples == n
    assert ident.cov.shape == (9, 2, 2)
    assert np.all(ident.sigma >= 0)
    assert np.all(ident.sigma < 1e-3)
    np.testing.assert_allclose(ident.sigma ** 2, ident.cov[:, 0, 0] + ident.cov[:, 1, 1],
                               rtol=1e-9, atol=1e-30)
    np.testing.assert_allclose(ident.k_applied, kap)
    assert len(ident.fits) == 3
    for i, f in enumerate(ident.fits):
        assert f.value("tau_s") == pytest.approx(TAU[i], rel=1e-4)
        assert f.value("beta") == pytest.approx(B[i], rel=1e-4)
    assert ident.fits[0].value("q") == pytest.approx(Q[0], rel=1e-3)
    assert ident.fits[1].value("q") == pytest.approx(Q[1], rel=1e-3)
    assert "q" not in ident.fits[2].names  # yaw has no gyroscopic partner


def test_state_feedback_identification_of_a_hand_flown_plant() -> None:
    k = _gains()
    parts = [_fly(k, 500, np.array(x0), None)[0] for x0 in
             ([0.2, 0.0, -0.2, 0.1, 0.3, 0.0], [-0.1, 0.4, 0.2, -0.3, -0.2, 0.4])]
    xs = np.vstack(parts) + 1e-10 * np.random.default_rng(5).standard_normal((1000, 6))
    g0 = np.array([[B[i] * k[i, 2 * i] * 0.9, B[i] * k[i, 2 * i + 1] * 1.1] for i in range(3)])
    ident = identify_flown(xs, DT, mode="state_feedback", gains0=g0, inertia_kg_m2=INERTIA,
                           segment_starts=[500])
    _, _, want = _hand_loop(k)
    for p in want:
        assert np.min(np.abs(ident.poles - p)) < 1e-3 * max(1.0, abs(p))
    assert ident.k_applied is None
    for i, f in enumerate(ident.fits):
        assert f.value("g_angle") == pytest.approx(B[i] * k[i, 2 * i], rel=1e-4)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"states": np.zeros((100, 5))}, r"^states must have shape \(n, 6\), got \(100, 5\)$"),
    ({"states": np.zeros(600)}, r"^states must have shape \(n, 6\), got \(600,\)$"),
    ({"mode": "known_input"}, r"^known_input needs the command and the applied gains$"),
    ({"mode": "known_input", "command": np.zeros((100, 3))},
     r"^known_input needs the command and the applied gains$"),
    ({"mode": "state_feedback"}, r"^state_feedback needs starting gains of shape \(3, 2\)$"),
    ({"mode": "state_feedback", "gains0": np.ones((2, 2))},
     r"^state_feedback needs starting gains of shape \(3, 2\)$"),
])
def test_bad_input_is_refused_in_one_line(kwargs: dict[str, object], message: str) -> None:
    args: dict[str, object] = {"states": np.zeros((100, 6)), "dt_s": DT,
                               "mode": "state_feedback"}
    args.update(kwargs)
    with pytest.raises(DesignInputError, match=message):
        identify_flown(**args)  # type: ignore[arg-type]


def _poles_at(theta: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Poles of the coupled sampled loop at theta = (tau, beta) per axis, then q1, q2."""
    a = np.zeros((9, 9))
    bm = np.zeros((9, 3))
    for i in range(3):
        tau, beta = theta[2 * i], theta[2 * i + 1]
        a[2 * i, 2 * i + 1] = 1.0
        a[2 * i + 1, 6 + i] = beta
        a[6 + i, 6 + i] = -1 / tau
        bm[6 + i, i] = 1 / tau
    a[1, 3], a[3, 1] = theta[6], theta[7]
    aug = np.zeros((12, 12))
    aug[:9, :9], aug[:9, 9:] = a * DT, bm * DT
    e = expm(aug)
    kfull = np.hstack([k, np.zeros((3, 3))])
    return np.log(np.linalg.eigvals(e[:9, :9] - e[:9, 9:] @ kfull).astype(complex)) / DT


def test_pole_sigma_is_the_delta_method_over_the_fits_covariances() -> None:
    """sigma of each pole = sqrt(J C J^T) over (Re, Im), with C block diagonal from the axis
    fits' own covariances of (tau, beta) and of q, and J by central differences of the
    eigenvalues of the hand-built loop (not ``closed_loop_poles``), poles matched by nearness."""
    rng = np.random.default_rng(6)
    k = _gains()
    n = 1500
    exc = np.repeat(rng.choice([-1.0, 1.0], (n // 5, 3)), 5, axis=0) * 2e-4
    xs, us = _fly(k, n, np.array([0.1, -0.2, -0.1, 0.3, 0.05, 0.2]), exc)
    xs = xs + rng.standard_normal(xs.shape) * np.tile([2e-4, 3e-3], 3)
    ident = identify_flown(xs, DT, mode="known_input", command=us, k_applied=k,
                           inertia_kg_m2=INERTIA)
    fits = ident.fits
    names = [("tau_s", "beta")] * 3
    theta = np.array([fits[i].value(nm) for i in range(3) for nm in names[i]]
                     + [fits[0].value("q"), fits[1].value("q")])
    cov = np.zeros((8, 8))
    for i in range(3):
        ix = [fits[i].names.index(nm) for nm in names[i]]
        cov[2 * i:2 * i + 2, 2 * i:2 * i + 2] = fits[i].cov[np.ix_(ix, ix)]
    cov[6, 6] = fits[0].std("q") ** 2
    cov[7, 7] = fits[1].std("q") ** 2
    p0 = _poles_at(theta, k)
    np.testing.assert_allclose(np.sort_complex(ident.poles), np.sort_complex(p0), atol=1e-6)
    jac = np.zeros((9, 2, 8))
    for j in range(8):
        h = 1e-6 * abs(theta[j])
        up, dn = theta.copy(), theta.copy()
        up[j] += h
        dn[j] -= h
        pu, pd = _poles_at(up, k), _poles_at(dn, k)
        for m, p in enumerate(p0):
            d = (pu[np.argmin(np.abs(pu - p))] - pd[np.argmin(np.abs(pd - p))]) / (2 * h)
            jac[m, :, j] = d.real, d.imag
    var = np.einsum("mik,kl,mil->m", jac, cov, jac)
    for m, p in enumerate(p0):
        i = int(np.argmin(np.abs(ident.poles - p)))
        assert ident.sigma[i] == pytest.approx(np.sqrt(var[m]), rel=1e-3), p
        np.testing.assert_allclose(ident.cov[i], jac[m] @ cov @ jac[m].T, rtol=2e-3,
                                   atol=2e-3 * var[m])
    assert np.all(ident.sigma > 0)


def test_without_inertia_no_rate_products_are_modelled() -> None:
    """A plant without the rate products, identified without inertias: the poles exact."""
    rng = np.random.default_rng(7)
    k = _gains()
    exc = np.repeat(rng.choice([-1.0, 1.0], (200, 3)), 5, axis=0) * 2e-4
    xs, us = _fly(k, 1000, np.array([0.1, -0.2, -0.1, 0.3, 0.05, 0.2]), exc, rigid=False)
    xs = xs + 1e-10 * rng.standard_normal(xs.shape)
    ident = identify_flown(xs, DT, mode="known_input", command=us, k_applied=k)
    for p in _hand_loop(k)[2]:
        assert np.min(np.abs(ident.poles - p)) < 1e-4 * max(1.0, abs(p))


def test_the_starting_lag_defaults_to_20_ms_and_is_passed_to_every_axis() -> None:
    """A loop of b k = 100 1/s^2, 20 1/s on every axis with lags of 20 ms, flown by hand:
    from the default start (20 ms) and from a start of 0.3 s (passed in) every lag and gain
    is found (the first pass's lag scan, #26). The start passed reaches every axis: from
    0.3 s each first pass also runs from there, so it takes more evaluations, exactly those
    of fit_axis's own fit from (0.3 s, 85, 17) on roll's signals (gains0 row by row)."""
    tau = np.full(3, 0.02)
    k = np.zeros((3, 6))
    for i in range(3):
        k[i, 2 * i:2 * i + 2] = 100.0 / B[i], 20.0 / B[i]
    parts = [_fly(k, 250, np.array(x0), None, tau=tau)[0] for x0 in
             ([0.02, 0.0, -0.02, 0.01, 0.03, 0.0], [-0.01, 0.04, 0.02, -0.03, -0.02, 0.04])]
    xs = np.vstack(parts) + 1e-10 * np.random.default_rng(8).standard_normal((500, 6))
    g0 = np.tile([100.0 * 0.85, 20.0 * 0.85], (3, 1))
    args = dict(mode="state_feedback", gains0=g0, inertia_kg_m2=INERTIA, segment_starts=[250])
    ident = identify_flown(xs, DT, **args)  # type: ignore[arg-type]
    for i, f in enumerate(ident.fits):
        assert f.value("tau_s") == pytest.approx(0.02, rel=1e-5), i
        assert f.value("g_angle") == pytest.approx(100.0, rel=1e-5), i
        assert f.value("g_rate") == pytest.approx(20.0, rel=1e-5), i
    for p in _hand_loop(k, tau=tau)[2]:
        assert np.min(np.abs(ident.poles - p)) < 1e-4 * max(1.0, abs(p))
    late = identify_flown(xs, DT, tau0_s=0.3, **args)  # type: ignore[arg-type]
    for i, (f, d) in enumerate(zip(late.fits, ident.fits, strict=True)):
        assert f.value("tau_s") == pytest.approx(0.02, rel=1e-5), i
        assert f.value("g_angle") == pytest.approx(100.0, rel=1e-5), i
        assert f.nfev > d.nfev, i
    from mavquad.axisfit import fit_axis

    ixx, iyy, izz = INERTIA
    own = fit_axis(xs[:, 0], xs[:, 1], DT, mode="state_feedback", other_rate_rad_s=xs[:, 3],
                   kin_rate_rad_s=euler_excess(xs)[:, 0], segment_starts=[250], tau0_s=0.3,
                   accel_rad_s2=-(izz - iyy) * xs[:, 3] * xs[:, 5] / ixx, gains0=(85.0, 17.0))
    assert late.fits[0].nfev == own.nfev
    np.testing.assert_allclose(late.fits[0].values, own.values, rtol=1e-9, atol=1e-12)


def _yaw_poles(tau: float, k_angle: float, k_rate: float) -> np.ndarray:
    """Poles of the sampled yaw loop alone (no coupling), lag tau, input gain B[2]."""
    a = np.array([[0, 1, 0], [0, 0, B[2]], [0, 0, -1 / tau]])
    aug = np.zeros((4, 4))
    aug[:3, :3], aug[2, 3] = a * DT, DT / tau
    e = expm(aug)
    z = np.linalg.eigvals(e[:3, :3] - e[:3, 3:] @ np.array([[k_angle, k_rate, 0.0]]))
    return np.sort_complex(np.log(z.astype(complex)) / DT)


def test_pole_sigma_near_a_double_pole_uses_a_small_enough_lag_step() -> None:
    """Yaw's rate gain set so that its two fast poles meet (a double real pole) at a lag
    2e-6 s below the flown 30 ms: near such a branch point p ~ p_c + c sqrt(tau - tau_c),
    so a central difference of step h misses dp/dtau by (h / 2e-6)^2 / 8. The delta
    method's step for the lag, 1e-6 x 30 ms, gives 3e-5; a step floored at 1e-6 s would
    give 3e-2 (measured: 2.8e-5 and 3.7e-2). Reference: the eigenvalue derivatives
    w^H dM v / (w^H v) (left and right eigenvectors by LAPACK) of the hand-built sampled
    loop M, dM from scipy's Frechet derivative of expm, over the fits' own covariances;
    every pole's sigma to 1e-3."""
    from scipy.linalg import expm_frechet
    from scipy.optimize import brentq

    k_angle = 2.5 ** 2 / B[2]
    tau_c = TAU[2] - 2e-6

    def split(k_rate: float) -> float:  # > 0: the fast pair complex; < 0: two real poles
        p = _yaw_poles(tau_c, k_angle, k_rate)[:2]
        return float(abs(p[0].imag)) if p[0].imag != 0 else -float(abs(p[0] - p[1]))

    k = _gains()
    k[2, 4] = k_angle
    k[2, 5] = brentq(split, 7.5 / B[2], 8.75 / B[2], xtol=1e-16, rtol=1e-15)
    rng = np.random.default_rng(4)
    n = 600
    exc = np.repeat(rng.choice([-1.0, 1.0], (n // 5, 3)), 5, axis=0) * 2e-4
    xs, us = _fly(k, n, np.array([0.1, -0.2, -0.1, 0.3, 0.05, 0.2]), exc)
    xs = xs + 1e-9 * rng.standard_normal(xs.shape)
    ident = identify_flown(xs, DT, mode="known_input", command=us, k_applied=k,
                           inertia_kg_m2=INERTIA)
    fits = ident.fits
    theta = np.array([fits[i].value(nm) for i in range(3) for nm in ("tau_s", "beta")]
                     + [fits[0].value("q"), fits[1].value("q")])
    assert 1.9e-6 < theta[4] - tau_c < 2.1e-6  # the fitted lag lands 2e-6 s above
    cov = np.zeros((8, 8))
    for i in range(3):
        ix = [fits[i].names.index(nm) for nm in ("tau_s", "beta")]
        cov[2 * i:2 * i + 2, 2 * i:2 * i + 2] = fits[i].cov[np.ix_(ix, ix)]
    cov[6, 6] = fits[0].std("q") ** 2
    cov[7, 7] = fits[1].std("q") ** 2
    aug = np.zeros((12, 12))
    for i in range(3):
        aug[2 * i, 2 * i + 1] = DT
        aug[2 * i + 1, 6 + i] = theta[2 * i + 1] * DT
        aug[6 + i, 6 + i] = -DT / theta[2 * i]
        aug[6 + i, 9 + i] = DT / theta[2 * i]
    aug[1, 3], aug[3, 1] = theta[6] * DT, theta[7] * DT
    kfull = np.hstack([k, np.zeros((3, 3))])
    e = expm(aug)
    z, v = np.linalg.eig(e[:9, :9] - e[:9, 9:] @ kfull)
    w = np.linalg.inv(v)  # its rows are the left eigenvectors, scaled so that w v = I
    jac = np.zeros((9, 2, 8))
    for j in range(8):
        da = np.zeros((12, 12))
        i = j // 2
        if j < 6 and j % 2 == 0:  # a lag: d(-1/tau)/dtau = 1/tau^2
            da[6 + i, 6 + i], da[6 + i, 9 + i] = DT / theta[j] ** 2, -DT / theta[j] ** 2
        elif j < 6:
            da[2 * i + 1, 6 + i] = DT
        else:
            da[(1, 3) if j == 6 else (3, 1)] = DT
        de = expm_frechet(aug, da, compute_expm=False)
        dz = np.einsum("ij,jk,ki->i", w, de[:9, :9] - de[:9, 9:] @ kfull, v)
        dp = dz / (z * DT)
        jac[:, 0, j], jac[:, 1, j] = dp.real, dp.imag
    var = np.einsum("mik,kl,mil->m", jac, cov, jac)
    p0 = np.log(z.astype(complex)) / DT
    fast = p0[np.argsort(np.abs(p0 - (-15.96)))[:2]]
    assert np.all(np.abs(fast.imag) < 0.2)  # the pair about to meet, at -15.96 +- 0.13i
    for m, p in enumerate(p0):
        i = int(np.argmin(np.abs(ident.poles - p)))
        assert abs(ident.poles[i] - p) < 1e-6 * abs(p)
        assert ident.sigma[i] == pytest.approx(np.sqrt(var[m]), rel=1e-3), p
