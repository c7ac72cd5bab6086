"""Closed-loop poles of a real attitude loop from its response to attitude-setpoint steps.

Per axis, the logged angle (deviation from its level before the doublet) is fitted with the
response of ``G(s) = g c0 / (s^2 + c1 s + c0)`` to the logged setpoint (held between
samples, simulated exactly by ``scipy.signal.lsim``) by least squares; the identified poles are
the roots of ``s^2 + c1 s + c0``. The prediction is fitted the same way: the design's K on
that axis with the airframe's actuator lag, ``b k_a / (tau s^3 + s^2 + b k_r s + b k_a)``,
simulated on the same setpoints, so what is compared is the same kind of number on both
sides. Uncertainty: standard errors of (c1, c0) from the fit's Jacobian and residual,
carried to the poles by finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["AxisFit", "fit_axis", "predicted_response", "AXES", "dominant", "LoopModel",
           "loop_polynomials"]

AXES = ("roll", "pitch", "yaw")
#: Resampling rate of the fit, Hz.
FIT_HZ = 100.0


@dataclass(frozen=True)
class AxisFit:
    """A second-order fit of one axis' setpoint-to-angle response."""

    poles: tuple[complex, complex]
    gain: float
    #: standard error of the dominant (slowest) pole (abs, 1/s)
    pole_sigma: float
    #: rms of the residual over rms of the response
    nrmse: float
    samples: int


def _roots(c1: float, c0: float) -> tuple[complex, complex]:
    roots = sorted(np.roots([1.0, c1, c0]).astype(complex), key=lambda z: (z.real, z.imag))
    return complex(roots[0]), complex(roots[1])


def _dominant(c1: float, c0: float) -> complex:
    return dominant(_roots(c1, c0))


def dominant(poles: tuple[complex, ...]) -> complex:
    """The slowest pole (largest real part; of a pair, the one with positive imaginary part)."""
    return max(poles, key=lambda z: (round(z.real, 12), z.imag))


def _resample(t_s: NDArray[np.float64], y: NDArray[np.float64], grid: NDArray[np.float64],
              hold: bool) -> NDArray[np.float64]:
    if hold:
        idx = np.clip(np.searchsorted(t_s, grid, side="right") - 1, 0, len(t_s) - 1)
        return np.asarray(y[idx], dtype=float)
    return np.interp(grid, t_s, y)


def fit_axis(t_s: NDArray[np.float64], angle_rad: NDArray[np.float64],
             sp_t_s: NDArray[np.float64], sp_rad: NDArray[np.float64], start_s: float,
             end_s: float, lead_s: float = 0.5) -> AxisFit:
    """Fit the window ``[start_s - lead_s, end_s]`` (vehicle time, s; angles in rad)."""
    from scipy import optimize, signal  # here, not at import: `log info` needs no scipy

    grid = np.arange(start_s - lead_s, end_s, 1.0 / FIT_HZ)
    y = _resample(t_s, angle_rad, grid, hold=False)
    r = _resample(sp_t_s, sp_rad, grid, hold=True)
    before = grid < start_s
    y = y - (np.mean(y[before]) if before.any() else y[0])
    r = r - (r[before][-1] if before.any() else r[0])
    tt = grid - grid[0]

    def resid(x: NDArray[np.float64]) -> NDArray[np.float64]:
        c1, c0, g = x
        _, out, _ = signal.lsim(([g * c0], [1.0, c1, c0]), r, tt)
        return np.asarray(out - y, dtype=float)

    best = None
    for c1, c0 in ((4.0, 8.0), (10.0, 25.0), (2.0, 4.0)):
        sol = optimize.least_squares(resid, [c1, c0, 1.0],
                                     bounds=([1e-3, 1e-3, 0.2], [200.0, 2000.0, 5.0]))
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    c1, c0, g = (float(v) for v in best.x)
    res = best.fun
    dof = max(1, len(res) - 3)
    s2 = float(res @ res) / dof
    try:
        cov = np.linalg.inv(best.jac.T @ best.jac) * s2
        sig = np.sqrt(np.clip(np.diag(cov)[:2], 0, None))
    except np.linalg.LinAlgError:
        sig = np.array([np.inf, np.inf])
    dom = _dominant(c1, c0)  # the slowest pole: the one the promise is read on
    dp = [abs(_dominant(c1 + sig[0], c0) - dom), abs(_dominant(c1, c0 + sig[1]) - dom)]
    # residuals are correlated (100 Hz samples of a ~1 Hz response): a factor of 3 on the
    # white-noise standard error, a deliberate widening
    sigma = 3.0 * float(np.hypot(dp[0], dp[1]))
    nrmse = float(np.sqrt(np.mean(res ** 2)) / max(np.sqrt(np.mean(y ** 2)), 1e-12))
    return AxisFit(_roots(c1, c0), g, sigma, nrmse, len(y))


@dataclass(frozen=True)
class LoopModel:
    """What a stack adds to the design's loop on one axis (0 = absent).

    ``gyro_lp_hz``: two-pole Butterworth low-pass on the measured rate the rate loop uses
    (PX4 IMU_GYRO_CUTOFF, ArduPilot INS_GYRO_FILTER); ``target_lp_hz``: one-pole low-pass on
    the rate target the angle loop hands the rate loop (ArduPilot ATC_RAT_*_FLTT);
    ``output_lp_hz``: one-pole low-pass on the command (PX4 MC_YAW_TQ_CUTOFF on yaw);
    ``drag_1_s``: the vehicle's angular damper over its inertia (PX4 SIH's SIH_KDW / I),
    ``omega' = a - drag omega``.
    """

    gyro_lp_hz: float = 0.0
    target_lp_hz: float = 0.0
    #: rate-loop integral over proportional gain, 1/s (ArduPilot ATC_RAT_*_I / _P)
    i_over_p_1_s: float = 0.0
    output_lp_hz: float = 0.0
    drag_1_s: float = 0.0


def loop_polynomials(k_angle: float, k_rate: float, b: float, tau_s: float,
                     model: LoopModel = LoopModel()
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Numerator and denominator of angle / angle setpoint for one axis.

    ``theta = b / (s^2 (tau s + 1)) u``, ``u = k_rate (1 + i / s) (T(s) P_angle (theta_r -
    theta) - F(s) s theta)`` with ``P_angle = k_angle / k_rate``, F the gyro filter, T the target
    filter (K in N per rad and N per rad/s, b in 1/(kg m), tau in s).
    """
    if model.gyro_lp_hz > 0:
        wc = 2 * np.pi * model.gyro_lp_hz
        nf, df = np.array([wc * wc]), np.array([1.0, np.sqrt(2) * wc, wc * wc])
    else:
        nf, df = np.array([1.0]), np.array([1.0])
    if model.target_lp_hz > 0:
        wt = 2 * np.pi * model.target_lp_hz
        nt, dt = np.array([wt]), np.array([1.0, wt])
    else:
        nt, dt = np.array([1.0]), np.array([1.0])
    plant = np.polymul([1.0, model.drag_1_s, 0.0], [tau_s, 1.0] if tau_s > 0 else [1.0])
    gain = b
    if model.output_lp_hz > 0:  # the command through wo / (s + wo)
        wo = 2 * np.pi * model.output_lp_hz
        plant = np.polymul(plant, [1.0, wo])
        gain = b * wo
    # a rate-loop PI: u = k_rate (1 + i / s) (error); multiply through by s
    pi_num = np.array([1.0, model.i_over_p_1_s])
    if model.i_over_p_1_s > 0:
        plant = np.polymul(plant, [1.0, 0.0])
    else:
        pi_num = np.array([1.0])
    den = np.polyadd(np.polymul(np.polymul(plant, df), dt),
                     gain * np.polymul(pi_num, np.polyadd(
                         k_rate * np.polymul(np.polymul([1.0, 0.0], nf), dt),
                         k_angle * np.polymul(nt, df))))
    num = gain * k_angle * np.polymul(pi_num, np.polymul(nt, df))
    return np.atleast_1d(num), np.atleast_1d(den)


def predicted_response(sp_t_s: NDArray[np.float64], sp_rad: NDArray[np.float64],
                       k_angle: float, k_rate: float, b: float, tau_s: float,
                       start_s: float, end_s: float, lead_s: float = 0.5,
                       model: LoopModel = LoopModel()
                       ) -> tuple[AxisFit, tuple[complex, ...]]:
    """The design's loop on one axis (with ``model``'s filters) simulated on the setpoints,
    fitted as :func:`fit_axis` fits the flight; also that loop's own poles."""
    from scipy import signal

    grid = np.arange(start_s - lead_s, end_s, 1.0 / FIT_HZ)
    r = _resample(sp_t_s, sp_rad, grid, hold=True)
    num, den = loop_polynomials(k_angle, k_rate, b, tau_s, model)
    _, y, _ = signal.lsim((num, den), r - r[0], grid - grid[0])
    poles = tuple(sorted((complex(z) for z in np.roots(den)), key=lambda z: (z.real, z.imag)))
    return fit_axis(grid, np.asarray(y), grid, r, start_s, end_s, lead_s), poles
