"""Structured identification of one attitude axis of the flown plant (output error).

Each axis of the vehicle that flies is, between samples ``T`` apart (zero-order hold),

    theta' = omega + kappa(t)                  kappa: Euler-kinematic excess, known
    omega' = a + d + q w_o(t)                  d: constant disturbance, q: gyroscopic coupling
    a'     = (c - a) / tau                     first-order actuator lag, in rad/s^2

with the command ``c`` held over each period. Two ways the command is known:

* ``known_input``: the command ``u`` (N, as the log recorded it) is known, ``c = beta u``
  with ``beta`` (= l / I, 1/(kg m)) fitted; the loop gains then come from the controller's
  own ``K``, which the caller regresses from the recorded command (exact). Offboard flights.
* ``state_feedback``: the controller fed back the true state, ``c = -(g_a theta + g_r omega)``
  with the two loop gains ``g`` (1/s^2, 1/s) fitted. Onboard flights, and any log without
  the command.

The fit is output error: the model's response (from a fitted initial state ``theta0, omega0,
a0``) to the known signals is compared with the measured angle and rate, each weighted by
its noise level; the residual is then measurement noise alone, which is white, so the
Gauss-Newton covariance is an honest one (inflated by the residual's measured
autocorrelation where model error colours it). For fixed nonlinear parameters (``tau``, and
``g`` in feedback mode) the response is linear in the rest (``theta0, omega0, a0, beta, d,
q``), which are eliminated by least squares (variable projection). Responses are computed
as transfer functions with :func:`scipy.signal.lfilter`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares, minimize_scalar
from scipy.signal import lfilter

from .errors import DesignInputError

__all__ = ["AxisFit", "FitMode", "fit_axis", "axis_transition", "gauss_newton_covariance"]

FitMode = Literal["known_input", "state_feedback"]
#: Range searched for the actuator lag, s.
LAG_BOUNDS_S = (5e-4, 0.3)
#: Lags (evenly spaced in log over :data:`LAG_BOUNDS_S`) at which each pass of a
#: ``known_input`` fit, and the first pass of a ``state_feedback`` fit, scans the cost.
_SCAN_LAGS = 15
#: Autocorrelation lags used to inflate the covariance for coloured residuals.
_ACF_LAGS = 25


@dataclass(frozen=True)
class AxisFit:
    """The fitted parameters of one axis.

    Attributes
    ----------
    mode : str
        ``known_input`` or ``state_feedback``.
    names : tuple of str
        Parameter names: ``tau_s``, then ``g_angle``, ``g_rate`` (feedback mode) or
        ``beta`` (known-input mode), ``d``, ``q``, ``theta0``, ``omega0``, ``a0``.
    values : numpy.ndarray
        Fitted values (s; 1/s^2, 1/s or 1/(kg m); rad/s^2; 1/s; rad, rad/s, rad/s^2).
    cov : numpy.ndarray
        Their covariance (units squared).
    noise : tuple of float
        Residual RMS of the angle (rad) and the rate (rad/s) of the first pass's fit: the
        noise levels the second pass weights by (:func:`fit_axis`, Notes).
    inflation : float
        Factor (>= 1) applied to the covariance for residual autocorrelation.
    samples : int
        Samples fitted.
    snr : float
        Signal-to-noise ratio of the fitted response (RMS over the noise RMS, rate channel).
    nfev : int
        Evaluations of the projected cost over both passes of the fit (:func:`fit_axis`,
        Notes): the lag scan's and Brent's (``known_input``), or the first pass's lag scan
        and each least-squares run's own, its finite-difference Jacobian not counted
        (scipy's convention; ``state_feedback``).
    converged : bool
        Whether every pass stopped on its tolerance, not on its evaluation budget (100 per
        least-squares pass by default, 500 Brent iterations): a fit that did not converge
        is suspect.
    """

    mode: str
    names: tuple[str, ...]
    values: NDArray[np.float64]
    cov: NDArray[np.float64]
    noise: tuple[float, float]
    inflation: float
    samples: int
    snr: float
    nfev: int = 0
    converged: bool = True

    def value(self, name: str) -> float:
        """One fitted value by name."""
        return float(self.values[self.names.index(name)])

    def std(self, name: str) -> float:
        """Standard error of one parameter."""
        i = self.names.index(name)
        return float(np.sqrt(max(self.cov[i, i], 0.0)))


def axis_transition(tau_s: float, dt_s: float
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Zero-order-hold ``(Phi, Gamma)`` of one axis ``[theta, omega, a]`` over ``dt_s``.

    ``Gamma`` columns: command ``c`` (rad/s^2, through the lag), an acceleration on
    ``omega`` (d, q w_o), a rate on ``theta`` (kappa). Closed form of the exponential.
    """
    lam = 1.0 / tau_s
    t = dt_s
    one_e = -np.expm1(-lam * t)  # 1 - exp(-lam t)
    phi = np.array([[1.0, t, t / lam - one_e / lam ** 2],
                    [0.0, 1.0, one_e / lam],
                    [0.0, 0.0, 1.0 - one_e]])
    gam = np.array([[t * t / 2 - t / lam + one_e / lam ** 2, t * t / 2, t],
                    [t - one_e / lam, t, 0.0],
                    [one_e, 0.0, 0.0]])
    return phi, gam


def _transfer(phi: NDArray[np.float64], cols: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Denominator (4,) and numerators (2, m, 4) in powers of ``1/z`` of
    ``c_i (zI - Phi)^-1 g_j`` for the outputs theta, omega (Faddeev-LeVerrier, 3 states)."""
    t1 = float(np.trace(phi))
    p2 = phi @ phi
    a1 = -t1
    a2 = 0.5 * (t1 * t1 - float(np.trace(p2)))
    a3 = -float(np.linalg.det(phi))
    eye = np.eye(3)
    c = eye[:2]
    n0 = c @ cols
    n1 = c @ (phi + a1 * eye) @ cols
    n2 = c @ (p2 + a1 * phi + a2 * eye) @ cols
    num = np.zeros((2, cols.shape[1], 4))
    num[:, :, 1], num[:, :, 2], num[:, :, 3] = n0, n1, n2
    return np.array([1.0, a1, a2, a3]), num


@dataclass
class _Problem:
    y: NDArray[np.float64]  # (n, 2)
    w: NDArray[np.float64]  # (2,) weights 1 / noise
    dt: float
    mode: FitMode
    u: NDArray[np.float64] | None
    other: NDArray[np.float64] | None
    kin: NDArray[np.float64] | None
    accel: NDArray[np.float64] | None = None
    bounds: list[tuple[int, int]] = field(default_factory=list)

    def parts(self, nl: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                      NDArray[np.float64], list[str]]:
        """Weighted responses at ``nl``: shared columns (n, 2, m), each sample's segment
        initial-state columns (n, 2, 3), the fixed known-input part (n, 2), the names."""
        n = self.y.shape[0]
        tau = float(np.exp(nl[0]))
        phi, gam = axis_transition(tau, self.dt)
        if self.mode == "state_feedback":
            phi = phi - gam[:, :1] @ np.array([[nl[1], nl[2], 0.0]])
        cols = []
        ins = []
        names = []
        if self.mode == "known_input":
            assert self.u is not None
            cols.append(gam[:, 0])
            ins.append(self.u)
            names.append("beta")
        cols.append(gam[:, 1])
        ins.append(np.ones(n))
        names.append("d")
        if self.other is not None:
            cols.append(gam[:, 1])
            ins.append(self.other)
            names.append("q")
        nfree = len(cols)
        if self.kin is not None:  # known inputs with coefficient 1: one summed response
            cols.append(gam[:, 2])
            ins.append(self.kin)
        if self.accel is not None:
            cols.append(gam[:, 1])
            ins.append(self.accel)
        den, num = _transfer(phi, np.concatenate([np.eye(3), np.column_stack(cols)], axis=1))
        uins = np.column_stack(ins)
        longest = max(b - a for a, b in self.bounds)
        imp = np.zeros(longest + 1)
        imp[0] = 1.0
        x0r = np.stack([np.stack([lfilter(num[i, j], den, imp)[1:] for j in range(3)], axis=1)
                        for i in range(2)], axis=1)  # (longest, 2, 3): the same per segment
        shared = np.zeros((n, 2, nfree))
        x0 = np.zeros((n, 2, 3))
        fixed = np.zeros((n, 2))
        for a, b in self.bounds:
            for i in range(2):
                for j in range(uins.shape[1]):
                    r = lfilter(num[i, 3 + j], den, uins[a:b, j])
                    if j < nfree:
                        shared[a:b, i, j] = r
                    else:
                        fixed[a:b, i] += r
            x0[a:b] = x0r[:b - a]
        for si in range(len(self.bounds)):
            sfx = "" if si == 0 else f"_{si}"
            names += [f"theta0{sfx}", f"omega0{sfx}", f"a0{sfx}"]
        w = self.w[None, :, None]
        return shared * w, x0 * w, fixed * self.w[None, :], names

    def basis(self, nl: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                      NDArray[np.float64], list[str]]:
        """Linear basis (n*2, p) and the fixed part (n*2,), both weighted.

        Columns: the shared parameters (beta, d, q), then each segment's initial state.
        """
        shared, x0, fixed, names = self.parts(nl)
        n, nfree = shared.shape[0], shared.shape[2]
        out = np.zeros((n, 2, nfree + 3 * len(self.bounds)))
        out[:, :, :nfree] = shared
        for si, (a, b) in enumerate(self.bounds):
            out[a:b, :, nfree + 3 * si:nfree + 3 * si + 3] = x0[a:b]
        return out.reshape(2 * n, -1), fixed.reshape(-1), names

    def target(self) -> NDArray[np.float64]:
        return (self.y * self.w[None, :]).reshape(-1)

    def solve(self, nl: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                      NDArray[np.float64], list[str]]:
        """Linear parameters and the weighted residual at nonlinear parameters ``nl``.

        Each segment's initial state is projected out within the segment (its columns touch
        no other rows), then the shared parameters are solved: cost linear in segments.
        """
        shared, x0, fixed, names = self.parts(nl)
        t = (self.y * self.w[None, :] - fixed)
        nfree = shared.shape[2]
        s_r, t_r, qs = [], [], []
        for a, b in self.bounds:
            q, r = np.linalg.qr(x0[a:b].reshape(-1, 3))
            sh = shared[a:b].reshape(-1, nfree)
            ts = t[a:b].reshape(-1)
            s_r.append(sh - q @ (q.T @ sh))
            t_r.append(ts - q @ (q.T @ ts))
            qs.append((q, r, sh, ts))
        sa, ta = np.vstack(s_r), np.concatenate(t_r)
        scale = np.linalg.norm(sa, axis=0)
        scale[scale == 0] = 1.0
        lin_s = np.linalg.lstsq(sa / scale, ta, rcond=None)[0] / scale
        x0s = []
        for q, r, sh, ts in qs:
            try:
                x0s.append(np.linalg.solve(r, q.T @ (ts - sh @ lin_s)))
            except np.linalg.LinAlgError:
                x0s.append(np.linalg.lstsq(r, q.T @ (ts - sh @ lin_s), rcond=None)[0])
        res = np.zeros_like(t)
        for (a, b), rr in zip(self.bounds, np.split(ta - sa @ lin_s,
                                                     np.cumsum([2 * (b - a) for a, b in
                                                                self.bounds])[:-1]),
                              strict=True):
            res[a:b] = rr.reshape(b - a, 2)
        return np.concatenate([lin_s, *x0s]), res.reshape(-1), names


def _acf_inflation(res: NDArray[np.float64]) -> float:
    """Variance factor of a mean of this residual vs white noise (Bartlett-windowed ACF)."""
    r = res - res.mean()
    var = float(r @ r) / r.size
    if var <= 0:
        return 1.0
    total = 1.0
    for k in range(1, min(_ACF_LAGS, r.size // 4) + 1):
        rho = float(r[k:] @ r[:-k]) / (r.size * var)
        total += 2.0 * (1.0 - k / (_ACF_LAGS + 1)) * rho
    return max(1.0, total)


def gauss_newton_covariance(jac: ArrayLike) -> NDArray[np.float64]:
    """``(J^T J)^+``, from the SVD of ``J`` with its columns scaled to unit norm.

    Parameters
    ----------
    jac : array_like, shape (m, p)
        The weighted residuals' Jacobian in the ``p`` parameters (weighted residual units
        per parameter unit).

    Returns
    -------
    numpy.ndarray, shape (p, p)
        The unscaled covariance (parameter units squared): multiply by the residual
        variance.

    Notes
    -----
    Fitted parameters' scales differ by up to 1e7 (beta ~ 3e3 1/(kg m) against a0 ~ 1e-3
    rad/s^2), so ``J^T J`` formed and inverted directly carries its condition number
    (~1e12) times eps of rounding, ~1e-4, whose last digits follow the BLAS kernel. With
    the columns scaled the SVD carries the scaled ``J``'s condition number times eps. A
    zero column (a parameter the data never moved) gets variance 0, as the pseudo-inverse
    gives it, and so does a direction whose scaled singular value is below
    ``max(m, p) eps`` of the largest.

    Examples
    --------
    >>> import numpy as np
    >>> j = np.array([[1.0, 0.0], [0.0, 1e-6], [0.0, 0.0]])
    >>> np.allclose(gauss_newton_covariance(j), np.diag([1.0, 1e12]))
    True
    """
    a = np.asarray(jac, dtype=float)
    norms = np.linalg.norm(a, axis=0)
    norms[norms == 0] = 1.0
    _, sv, vt = np.linalg.svd(a / norms, full_matrices=False)
    keep = sv > (sv[0] if sv.size else 0.0) * max(a.shape) * np.finfo(float).eps
    v = vt[keep].T / sv[keep]
    return np.asarray((v @ v.T) / np.outer(norms, norms))


def _as_vector(v: ArrayLike | None, n: int, name: str) -> NDArray[np.float64] | None:
    if v is None:
        return None
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise DesignInputError(f"{name} must be finite with {n} samples, got shape {a.shape}")
    return a


def fit_axis(angle_rad: ArrayLike, rate_rad_s: ArrayLike, dt_s: float, *,
             mode: FitMode = "state_feedback", command: ArrayLike | None = None,
             other_rate_rad_s: ArrayLike | None = None, kin_rate_rad_s: ArrayLike | None = None,
             accel_rad_s2: ArrayLike | None = None, segment_starts: ArrayLike | None = None,
             tau0_s: float = 0.02, gains0: tuple[float, float] | None = None,
             max_nfev: int = 100) -> AxisFit:
    """Fit one axis of the flown plant to its measured angle and rate (output error).

    Parameters
    ----------
    angle_rad, rate_rad_s : array_like, shape (n,)
        Uniformly sampled angle (rad) and body rate (rad/s), sample ``k`` at ``k dt_s``.
    dt_s : float
        Sample period, s; the command is held over each period (zero-order hold).
    mode : {"state_feedback", "known_input"}
        How the command is known (module docstring).
    command : array_like, shape (n,), optional
        The command applied from each sample on, N (``known_input`` mode; required there).
    other_rate_rad_s : array_like, shape (n,), optional
        The other axis's body rate (rad/s) for the gyroscopic coupling ``q`` (roll and pitch).
    kin_rate_rad_s : array_like, shape (n,), optional
        Euler angle rate minus body rate (rad/s), a known input on the angle.
    accel_rad_s2 : array_like, shape (n,), optional
        A known angular acceleration on the rate (rad/s^2), e.g. the rigid body's
        ``-(I_zz - I_yy) q r / I_xx`` from the measured rates.
    segment_starts : array_like of int, optional
        Indices where a new segment (a reset: a fresh initial state) starts in the
        concatenated samples; 0 is implied. The parameters are shared, each segment has
        its own initial state.
    tau0_s : float
        Starting actuator lag, s.
    gains0 : (float, float), optional
        Starting loop gains ``(g_angle 1/s^2, g_rate 1/s)`` (``state_feedback`` mode).
    max_nfev : int
        Evaluation budget of each least-squares pass (``state_feedback`` mode); a pass that
        uses it up without meeting a tolerance makes the fit ``converged=False``.

    Returns
    -------
    AxisFit

    Raises
    ------
    DesignInputError
        Bad shapes or values, or too few samples (fewer than 50), or ``max_nfev`` below 1.

    Notes
    -----
    Two passes: the first weights each channel by its noise level estimated from second
    differences (their standard deviation over sqrt(6), exact for white noise; 1e-9 for a
    channel whose second differences are all equal: taken as noise-free), the second by the
    first fit's residual RMS, started from the first's result. In ``known_input``
    mode each pass evaluates the cost at 15 lags evenly spaced in log over
    :data:`LAG_BOUNDS_S` and refines between the lowest one's neighbours (the first, when
    several tie) by bounded Brent to 1e-7 in log tau; in ``state_feedback`` mode it runs
    :func:`scipy.optimize.least_squares` (trust region, at most ``max_nfev`` evaluations),
    and the first pass also evaluates the cost at those 15 lags with the starting gains and,
    when the lowest lies more than half a scan step from the starting lag, runs the least
    squares from there too, keeping the lower end: a start in another valley of the lag
    (one outside the range is clipped onto its edge) reaches the same optimum.
    """
    y = np.column_stack([np.asarray(angle_rad, dtype=float).ravel(),
                         np.asarray(rate_rad_s, dtype=float).ravel()])
    n = y.shape[0]
    if n < 50 or not np.all(np.isfinite(y)):
        raise DesignInputError(f"an axis fit needs at least 50 finite samples, got {n}")
    if not (dt_s > 0 and np.isfinite(dt_s)):
        raise DesignInputError(f"sample period must be positive, got {dt_s}")
    u = _as_vector(command, n, "command")
    if mode == "known_input" and u is None:
        raise DesignInputError("known_input mode needs the command")
    if mode not in ("known_input", "state_feedback"):
        raise DesignInputError(f"unknown fit mode {mode!r}")
    if mode == "state_feedback" and gains0 is None:
        raise DesignInputError("state_feedback mode needs starting gains")
    if max_nfev < 1:
        raise DesignInputError(f"max_nfev must be at least 1, got {max_nfev}")
    prob = _Problem(y, np.ones(2), dt_s, mode, u, _as_vector(other_rate_rad_s, n, "other rate"),
                    _as_vector(kin_rate_rad_s, n, "kinematic rate"),
                    _as_vector(accel_rad_s2, n, "known acceleration"))
    cuts = sorted({0, *(int(v) for v in np.asarray(
        [] if segment_starts is None else segment_starts).ravel()), n})
    if cuts[0] < 0 or cuts[-1] > n or any(b - a < 10 for a, b in zip(cuts, cuts[1:], strict=False)):
        raise DesignInputError("segments must lie within the samples, each at least 10 long")
    prob.bounds = list(zip(cuts[:-1], cuts[1:], strict=True))
    # starting weights from second differences (white noise dominates them at 250 Hz)
    lvl = np.std(np.diff(y, 2, axis=0), axis=0) / np.sqrt(6.0)
    lvl[lvl <= 0] = 1e-9
    prob.w = 1.0 / lvl
    lo, hi = np.log(LAG_BOUNDS_S[0]), np.log(LAG_BOUNDS_S[1])
    nl, nfev, converged = _optimise(prob, np.log(np.clip(tau0_s, *LAG_BOUNDS_S)), gains0, lo, hi,
                                    max_nfev, scan=True)
    for _ in range(1):  # re-weight by the residual levels, refit from there
        _, res, _ = prob.solve(nl)
        rr = res.reshape(n, 2) / prob.w[None, :]
        lvl = np.sqrt(np.mean(rr ** 2, axis=0))
        lvl[lvl <= 0] = 1e-12
        prob.w = 1.0 / lvl
        nl, k, ok = _optimise(prob, nl[0], None if mode == "known_input" else (nl[1], nl[2]),
                              lo, hi, max_nfev)
        nfev, converged = nfev + k, converged and ok
    lin, res, lin_names = prob.solve(nl)
    # Gauss-Newton covariance of every parameter; nonlinear columns by central differences
    a, _, _ = prob.basis(nl)
    cols = []
    for i in range(nl.size):
        h = 1e-5 * max(1.0, abs(nl[i]))
        up, dn = nl.copy(), nl.copy()
        up[i] += h
        dn[i] -= h
        au, fu, _ = prob.basis(up)
        ad, fd, _ = prob.basis(dn)
        cols.append(((au @ lin + fu) - (ad @ lin + fd)) / (2 * h))
    jac = np.column_stack([*cols, a])
    p = jac.shape[1]
    s2 = float(res @ res) / max(1, res.size - p)
    rr = res.reshape(n, 2)
    infl = max(_acf_inflation(rr[:, 0]), _acf_inflation(rr[:, 1]))
    cov = gauss_newton_covariance(jac) * s2 * infl
    # to physical units: tau = exp(nl0)
    tau = float(np.exp(nl[0]))
    conv = np.ones(p)
    conv[0] = tau
    cov = cov * np.outer(conv, conv)
    nl_names = ["tau_s"] + (["g_angle", "g_rate"] if mode == "state_feedback" else [])
    values = np.concatenate([[tau], nl[1:], lin])
    names = tuple(nl_names + lin_names)
    fitted = prob.target().reshape(n, 2) - rr
    sig = fitted / prob.w[None, :]
    snr = float(np.sqrt(np.mean(sig[:, 1] ** 2)) / lvl[1])
    return AxisFit(mode, names, values, cov, (float(lvl[0]), float(lvl[1])), infl, n, snr,
                   nfev, converged)


def _optimise(prob: _Problem, log_tau0: float, gains0: tuple[float, float] | None,
              lo: float, hi: float, max_nfev: int, *, scan: bool = False
              ) -> tuple[NDArray[np.float64], int, bool]:
    """Nonlinear parameters ``[log tau, (g_angle, g_rate)]`` minimising the projected residual,
    the cost's evaluations, and whether the optimiser met its tolerance.

    ``scan`` (``state_feedback``, first pass): the least squares also starts from the lag of
    the lowest cost on the :data:`_SCAN_LAGS` grid at the starting gains, and the lower of the
    two ends is kept, so a start in another valley of the lag does not decide the result."""
    if prob.mode == "known_input":
        def cost(lt: float) -> float:
            _, r, _ = prob.solve(np.array([lt]))
            return float(r @ r)
        # a coarse scan first (the cost has a single valley in log tau, but may be flat)
        grid = np.linspace(lo, hi, _SCAN_LAGS)
        costs = [cost(g) for g in grid]
        j = int(np.argmin(costs))
        a, b = grid[max(0, j - 1)], grid[min(grid.size - 1, j + 1)]
        best = minimize_scalar(cost, bounds=(a, b), method="bounded",
                               options={"xatol": 1e-7})
        return np.array([float(best.x)]), grid.size + int(best.nfev), bool(best.success)
    assert gains0 is not None
    scale = np.array([1.0, max(abs(gains0[0]), 1e-3), max(abs(gains0[1]), 1e-3)])

    def fun(z: NDArray[np.float64]) -> NDArray[np.float64]:
        return prob.solve(z * scale)[1]

    starts = [log_tau0]
    nfev = 0
    if scan:
        grid = np.linspace(lo, hi, _SCAN_LAGS)
        costs = []
        for g in grid:
            r = fun(np.array([g, gains0[0], gains0[1]]) / scale)
            costs.append(float(r @ r))
        nfev += grid.size
        best_lag = float(grid[int(np.argmin(costs))])
        if abs(best_lag - log_tau0) > 0.5 * (hi - lo) / (_SCAN_LAGS - 1):
            starts.insert(0, best_lag)  # first: it wins ties
    ends = []
    for lt in starts:
        x0 = np.array([lt, gains0[0], gains0[1]])
        sol = least_squares(fun, x0 / scale, bounds=([lo, -np.inf, -np.inf],
                                                     [hi, np.inf, np.inf]),
                            x_scale=1.0, xtol=1e-8, ftol=1e-10, gtol=1e-8, max_nfev=max_nfev)
        nfev += int(sol.nfev)
        ends.append((float(sol.cost), np.asarray(sol.x * scale), bool(sol.status > 0)))
    _, x_end, ok = min(ends, key=lambda e: e[0])
    return x_end, nfev, ok
