"""Identification of a real stack's attitude loop: a known-structure fit of its cascade.

One axis of PX4's or ArduPilot's attitude control flying our airframe is, in the linear
regime (continuous time; ``r`` the logged attitude setpoint, rad):

    rate target  w_t = P_angle (r - theta)          (through a one-pole target filter, if any)
    rate error   e   = w_t - omega_f                (omega_f: omega through the gyro filter)
    command      c   = g_r (e + i xi),  xi' = e     (rate P, and the rate integral I / P)
    lag          a'  = (c - a) / tau                (normalised torque -> airframe, 1/s^2)
    body         theta' = omega,  omega' = a + d    (d: constant disturbance, rad/s^2)

with ``g_r = b k_rate`` (1/s: rate P times the stated torque authority over the inertia),
``g_a = b k_angle = P_angle g_r`` (1/s^2) and the lag ``tau`` (s) the unknowns; the
integral ratio ``i`` (1/s) and the filters are what the stack's parameters say
(:class:`~.stepid.LoopModel`). The fit is output error on the logged angle and body rate
(each weighted by its residual level), the setpoint held between samples (zero-order hold,
exact discretisation); the initial state, ``d`` and a constant angle offset enter linearly
and are projected out (variable projection), so the least-squares search is over
``(log g_a, log g_r, log tau)`` only. Uncertainty: Gauss-Newton covariance of those three
from the projected Jacobian and the residual variance, inflated by the residual's
autocorrelation (Bartlett window), carried to each closed-loop pole (the eigenvalues of the
cascade) by finite differences. Poles are compared by :func:`mavquad.verdict.decide`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .stepid import LoopModel

__all__ = ["CascadeFit", "cascade_matrices", "cascade_poles", "fit_cascade", "MAX_FIT_HZ"]

#: The fit's grid is the logged rate, at most this (Hz).
MAX_FIT_HZ = 250.0
_NO_EXTRAS = LoopModel()
#: Autocorrelation lags (samples) of the covariance inflation.
ACF_LAGS = 60


@dataclass(frozen=True)
class CascadeFit:
    """The fitted cascade of one axis.

    Attributes
    ----------
    g_angle_1_s2, g_rate_1_s, tau_s : float
        Fitted loop gains (1/s^2, 1/s) and lag (s).
    cov_log : numpy.ndarray, shape (3, 3)
        Covariance of their logarithms.
    poles : numpy.ndarray of complex
        Closed-loop poles of the fitted cascade (rad/s), sorted by real part.
    sigma : numpy.ndarray
        Standard error of each pole, RMS modulus of its complex error (rad/s).
    noise : tuple of float
        Residual RMS of the angle (rad) and the rate (rad/s).
    nrmse : float
        Angle residual RMS over the angle response RMS.
    inflation : float
        Covariance factor for residual autocorrelation (>= 1).
    samples : int
    dt_s : float
    """

    g_angle_1_s2: float
    g_rate_1_s: float
    tau_s: float
    cov_log: NDArray[np.float64]
    poles: NDArray[np.complex128]
    sigma: NDArray[np.float64]
    noise: tuple[float, float]
    nrmse: float
    inflation: float
    samples: int
    dt_s: float
    #: fitted delay of the setpoint's effect after its logged time, s
    delay_s: float = 0.0


def cascade_matrices(g_angle: float, g_rate: float, tau_s: float, model: LoopModel
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Continuous ``(A, B, E)`` of one axis' cascade: states ``theta, omega, a`` then the
    integral, target-filter and gyro-filter states the model has; ``B`` the setpoint input,
    ``E`` a constant acceleration on ``omega``."""
    names = ["theta", "omega", "a"]
    if model.i_over_p_1_s > 0:
        names.append("xi")
    if model.target_lp_hz > 0:
        names.append("wt")
    if model.output_lp_hz > 0:
        names.append("cf")
    if model.gyro_lp_hz > 0:  # last: _rate_row finds the filtered rate there
        names += ["f", "df"]
    n = len(names)
    ix = {k: i for i, k in enumerate(names)}
    a_m = np.zeros((n, n))
    b_v = np.zeros(n)
    e_v = np.zeros(n)
    p_angle = g_angle / g_rate
    # rate target as a row over states (+ setpoint coefficient)
    wt_row = np.zeros(n)
    wt_r = 0.0
    if model.target_lp_hz > 0:
        w = 2 * np.pi * model.target_lp_hz
        a_m[ix["wt"], ix["theta"]] = -w * p_angle
        a_m[ix["wt"], ix["wt"]] = -w
        b_v[ix["wt"]] = w * p_angle
        wt_row[ix["wt"]] = 1.0
    else:
        wt_row[ix["theta"]] = -p_angle
        wt_r = p_angle
    om_row = np.zeros(n)
    if model.gyro_lp_hz > 0:
        w = 2 * np.pi * model.gyro_lp_hz
        a_m[ix["f"], ix["df"]] = 1.0
        a_m[ix["df"], ix["omega"]] = w * w
        a_m[ix["df"], ix["f"]] = -w * w
        a_m[ix["df"], ix["df"]] = -np.sqrt(2) * w
        om_row[ix["f"]] = 1.0
    else:
        om_row[ix["omega"]] = 1.0
    err_row, err_r = wt_row - om_row, wt_r
    c_row, c_r = g_rate * err_row, g_rate * err_r
    if model.i_over_p_1_s > 0:
        a_m[ix["xi"]] += err_row
        b_v[ix["xi"]] += err_r
        c_row = c_row.copy()
        c_row[ix["xi"]] += g_rate * model.i_over_p_1_s
    if model.output_lp_hz > 0:  # the command through a one-pole low-pass: cf' = w (c - cf)
        w = 2 * np.pi * model.output_lp_hz
        a_m[ix["cf"]] = w * c_row
        a_m[ix["cf"], ix["cf"]] -= w
        b_v[ix["cf"]] += w * c_r
        c_row = np.zeros(n)
        c_row[ix["cf"]] = 1.0
        c_r = 0.0
    a_m[ix["theta"], ix["omega"]] = 1.0
    a_m[ix["omega"], ix["a"]] = 1.0
    a_m[ix["omega"], ix["omega"]] = -model.drag_1_s
    a_m[ix["a"]] = c_row / tau_s
    a_m[ix["a"], ix["a"]] -= 1.0 / tau_s
    b_v[ix["a"]] += c_r / tau_s
    e_v[ix["omega"]] = 1.0
    return a_m, b_v, e_v


def cascade_poles(g_angle: float, g_rate: float, tau_s: float, model: LoopModel
                  ) -> NDArray[np.complex128]:
    """Closed-loop poles of the cascade (rad/s), sorted by real part then imaginary part."""
    a_m = cascade_matrices(g_angle, g_rate, tau_s, model)[0]
    return np.asarray(sorted(np.linalg.eigvals(a_m).astype(complex),
                             key=lambda z: (z.real, z.imag)), dtype=complex)


def _poles_at(log_gains: NDArray[np.float64], model: LoopModel) -> NDArray[np.complex128]:
    """:func:`cascade_poles` at the log-parameters ``(ln g_angle, ln g_rate, ln tau_s)``."""
    g_a, g_r, tau = (float(v) for v in np.exp(log_gains[:3]))
    return cascade_poles(g_a, g_r, tau, model)


def held_average(sp_t_s: NDArray[np.float64], sp_rad: NDArray[np.float64],
                 grid_s: NDArray[np.float64], dt_s: float) -> NDArray[np.float64]:
    """The setpoint (held from each sample to the next) averaged over each grid interval
    ``[grid_k, grid_k + dt_s)``: exact in the step times, so a step between grid samples
    enters at its own time (to second order), not at the next sample."""
    st = np.asarray(sp_t_s, dtype=float)
    sv = np.asarray(sp_rad, dtype=float)
    cum = np.concatenate([[0.0], np.cumsum(sv[:-1] * np.diff(st))])

    def integral(t: NDArray[np.float64]) -> NDArray[np.float64]:
        i = np.clip(np.searchsorted(st, t, side="right") - 1, 0, st.size - 1)
        return np.asarray(cum[i] + sv[i] * (t - st[i]), dtype=float)

    return (integral(grid_s + dt_s) - integral(grid_s)) / dt_s


@dataclass
class _Data:
    grid: NDArray[np.float64]
    dt: float
    sp_t: NDArray[np.float64]
    sp: NDArray[np.float64]
    y: NDArray[np.float64]
    model: LoopModel
    #: the full nonlinear vector (log g_a, log g_r, log tau, delay) and which are fitted
    nl0: NDArray[np.float64]
    mask: NDArray[np.bool_]
    rate_row: int = 1

    def full(self, free: NDArray[np.float64]) -> NDArray[np.float64]:
        nl = self.nl0.copy()
        nl[self.mask] = free
        return nl

    def r(self, delay_s: float) -> NDArray[np.float64]:
        r = held_average(self.sp_t + delay_s, self.sp, self.grid, self.dt)
        return np.asarray(r - r[0], dtype=float)


def _expm(m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Matrix exponential by scaling and squaring a Taylor series (small matrices: plain
    matrix products, which stay fast where a threaded BLAS is slow on a busy machine)."""
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    k = max(0, int(np.ceil(np.log2(norm / 0.25))) if norm > 0.25 else 0)
    a = m / (2.0 ** k)
    out = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for j in range(1, 13):
        term = term @ a / j
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


def _transfer(ad: NDArray[np.float64], cols: NDArray[np.float64], rows: tuple[int, int]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Denominator (ns+1,) and numerators (2, m, ns+1) in powers of ``1/z`` of
    ``c_i (zI - Ad)^-1 g_j`` for the outputs ``rows`` (angle, rate; Faddeev-LeVerrier)."""
    ns = ad.shape[0]
    eye = np.eye(ns)
    den = np.zeros(ns + 1)
    den[0] = 1.0
    num = np.zeros((2, cols.shape[1], ns + 1))
    nk = eye
    for k in range(1, ns + 1):
        num[:, :, k] = (nk @ cols)[list(rows)]
        an = ad @ nk
        den[k] = -float(np.trace(an)) / k
        nk = an + den[k] * eye
    return den, num


def _rate_row(model: LoopModel, rate_filtered: bool) -> int:
    """Which state the logged rate is: omega, or the gyro filter's output (the last two
    states are the filter's when it is modelled)."""
    if rate_filtered and model.gyro_lp_hz > 0:
        return cascade_matrices(1.0, 1.0, 1.0, model)[0].shape[0] - 2
    return 1


def _responses(nl: NDArray[np.float64], model: LoopModel, r: NDArray[np.float64], dt: float,
               rate_row: int = 1) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Setpoint response (n, 2) and linear columns (n, 2, m): initial state, d, angle offset."""
    from scipy import signal  # here, not at import: `log info` and errors need no scipy

    g_a, g_r, tau = np.exp(nl[:3])
    a_m, b_v, e_v = cascade_matrices(float(g_a), float(g_r), float(tau), model)
    ns = a_m.shape[0]
    big = np.zeros((ns + 2, ns + 2))
    big[:ns, :ns] = a_m * dt
    big[:ns, ns] = b_v * dt
    big[:ns, ns + 1] = e_v * dt
    ex = _expm(big)
    ad, bd, ed = ex[:ns, :ns], ex[:ns, ns], ex[:ns, ns + 1]
    n = r.size
    rows = (0, rate_row)
    den, num = _transfer(ad, np.column_stack([bd, ed, ad]), rows)
    forced = np.column_stack([signal.lfilter(num[i, 0], den, r) for i in range(2)])
    cols = np.zeros((n, 2, ns + 2))
    imp = np.zeros(n)
    imp[0] = 1.0
    ones = np.ones(n)
    for i in range(2):
        cols[:, i, ns] = signal.lfilter(num[i, 1], den, ones)
        for j in range(ns):
            h = signal.lfilter(num[i, 2 + j], den, imp)
            h[0] = 1.0 if rows[i] == j else 0.0
            cols[:, i, j] = h
    cols[:, 0, ns + 1] = 1.0  # angle offset (estimator or level bias)
    return forced, cols


def _solve(free: NDArray[np.float64], data: _Data, w: NDArray[np.float64]
           ) -> NDArray[np.float64]:
    nl = data.full(free)
    forced, cols = _responses(nl, data.model, data.r(float(nl[3])), data.dt, data.rate_row)
    t = ((data.y - forced) * w[None, :]).reshape(-1)
    basis = (cols * w[None, :, None]).reshape(t.size, -1)
    scale = np.sqrt(np.einsum("ij,ij->j", basis, basis))
    scale[scale == 0] = 1.0
    bs = basis / scale
    gram = np.einsum("ij,ik->jk", bs, bs)
    coef = np.linalg.lstsq(gram, np.einsum("ij,i->j", bs, t), rcond=1e-12)[0]
    return np.asarray(t - np.einsum("ij,j->i", bs, coef), dtype=float)


def _inflation(res: NDArray[np.float64]) -> float:
    r = res - res.mean()
    var = float(r @ r) / r.size
    if var <= 0:
        return 1.0
    total = 1.0
    for k in range(1, min(ACF_LAGS, r.size // 4) + 1):
        rho = float(r[k:] @ r[:-k]) / (r.size * var)
        total += 2.0 * (1.0 - k / (ACF_LAGS + 1)) * rho
    return max(1.0, total)


def _match(ref: NDArray[np.complex128], new: NDArray[np.complex128]) -> NDArray[np.complex128]:
    out = np.empty_like(ref)
    free = np.ones(new.size, dtype=bool)
    for i, p in enumerate(ref):
        j = int(np.argmin(np.where(free, np.abs(new - p), np.inf)))
        free[j] = False
        out[i] = new[j]
    return out


def fit_cascade(t_s: NDArray[np.float64], angle_rad: NDArray[np.float64],
                rate_rad_s: NDArray[np.float64], sp_t_s: NDArray[np.float64],
                sp_rad: NDArray[np.float64], start_s: float, end_s: float, *,
                model: LoopModel = _NO_EXTRAS, guess: tuple[float, float, float],
                fit_lag: bool = True, rate_filtered: bool = True, lead_s: float = 0.5
                ) -> CascadeFit:
    """Fit one axis over ``[start_s - lead_s, end_s]`` (log time, s).

    Parameters
    ----------
    t_s, angle_rad, rate_rad_s : numpy.ndarray
        Logged angle (rad) and body rate (rad/s) of the axis at their times (s).
    sp_t_s, sp_rad : numpy.ndarray
        The attitude setpoint of the axis (rad) at its times (s), held between samples.
    start_s, end_s : float
        The excited window.
    model : LoopModel
        What the stack runs besides P_angle and rate P (integral ratio, filters).
    guess : (float, float, float)
        Starting ``(g_angle 1/s^2, g_rate 1/s, tau s)``, e.g. the design's.
    fit_lag : bool
        Fit the lag too; when False it is held at ``guess[2]`` (the airframe's known lag:
        the loop gains are then what is identified).
    rate_filtered : bool
        The logged rate is the gyro filter's output, the rate the rate loop sees (PX4
        vehicle_angular_velocity and ArduPilot's AHRS gyro both are), not the body's.
    lead_s : float
        Level flight kept before the window, s.

    Returns
    -------
    CascadeFit

    Raises
    ------
    ValueError
        Fewer than 100 samples in the window.
    """
    from scipy import optimize  # here, not at import: `log info` needs no scipy

    from mavquad.axisfit import gauss_newton_covariance

    t = np.asarray(t_s, dtype=float)
    keep = (t >= start_s - lead_s) & (t <= end_s)
    if keep.sum() < 100:
        raise ValueError(f"{int(keep.sum())} samples in the window, need at least 100")
    dts = np.diff(t[keep])
    dt = max(float(np.median(dts[dts > 0])), 1.0 / MAX_FIT_HZ)
    grid = np.arange(start_s - lead_s, end_s, dt)
    y = np.column_stack([np.interp(grid, t, np.asarray(angle_rad, dtype=float)),
                         np.interp(grid, t, np.asarray(rate_rad_s, dtype=float))])
    y = y - np.array([y[0, 0], 0.0])
    nl0 = np.concatenate([np.log(np.asarray(guess, dtype=float)), [0.0]])
    mask = np.array([True, True, fit_lag, True])
    data = _Data(grid, dt, np.asarray(sp_t_s, dtype=float), np.asarray(sp_rad, dtype=float), y,
                 model, nl0, mask, _rate_row(model, rate_filtered))
    xs = np.array([1.0, 1.0, 1.0, 0.01])[mask]
    # first pass: weights from the signals' spread; then from the residual levels
    w = 1.0 / np.maximum(np.std(y, axis=0), 1e-9)
    x0 = nl0[mask]
    sol = None
    for _ in range(3):
        sol = optimize.least_squares(_solve, x0, args=(data, w), method="lm", x_scale=xs,
                                     diff_step=1e-5)
        res = sol.fun.reshape(-1, 2) / w[None, :]
        w = 1.0 / np.maximum(np.sqrt(np.mean(res ** 2, axis=0)), 1e-12)
        x0 = sol.x
    assert sol is not None
    sol = optimize.least_squares(_solve, x0, args=(data, w), method="lm", x_scale=xs,
                                 diff_step=1e-5)
    res_w = sol.fun.reshape(-1, 2)
    noise_t = tuple(float(v) for v in np.sqrt(np.mean((res_w / w[None, :]) ** 2, axis=0)))
    n_lin = cascade_matrices(1.0, 1.0, 1.0, model)[0].shape[0] + 2
    dof = max(1, sol.fun.size - int(mask.sum()) - n_lin)
    s2 = float(sol.fun @ sol.fun) / dof
    infl = max(_inflation(res_w[:, 0]), _inflation(res_w[:, 1]))
    # a parameter the window does not determine gets an infinite sigma, not the
    # pseudo-inverse's 0
    jac_ok = np.all(np.isfinite(sol.jac))
    if jac_ok and np.linalg.matrix_rank(sol.jac / np.maximum(
            np.linalg.norm(sol.jac, axis=0), 1e-300)) == sol.jac.shape[1]:
        cov_free = gauss_newton_covariance(sol.jac) * s2 * infl
        cov = np.zeros((4, 4))
        cov[np.ix_(mask, mask)] = cov_free
        cov = cov[:3, :3]
    else:
        cov = np.full((3, 3), np.inf)
    nl = data.full(sol.x)
    g_a, g_r, tau = (float(v) for v in np.exp(nl[:3]))
    p0 = cascade_poles(g_a, g_r, tau, model)
    jac = np.zeros((p0.size, 2, 3))
    for k in range(3):
        h = 1e-5
        up, dn = nl[:3].copy(), nl[:3].copy()
        up[k] += h
        dn[k] -= h
        pu = _match(p0, _poles_at(up, model))
        pd = _match(p0, _poles_at(dn, model))
        dp = (pu - pd) / (2 * h)
        jac[:, 0, k], jac[:, 1, k] = dp.real, dp.imag
    if np.all(np.isfinite(cov)):
        pc = np.einsum("pik,kl,pjl->pij", jac, cov, jac)
        sigma = np.sqrt(np.maximum(pc[:, 0, 0] + pc[:, 1, 1], 0.0))
    else:
        sigma = np.full(p0.size, np.inf)
    nrmse = noise_t[0] / max(float(np.sqrt(np.mean(y[:, 0] ** 2))), 1e-12)
    return CascadeFit(g_a, g_r, tau, cov, p0, sigma, (noise_t[0], noise_t[1]), nrmse, infl,
                      grid.size, dt, float(nl[3]))
