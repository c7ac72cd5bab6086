"""What every stack's element checks share: the verdict record, its thresholds, the
numerics (fits, filters run over runs of samples) and quaternions."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

EXPLAINED, NOT_EXPLAINED, NOT_CHECKABLE = "explained", "not explained", "not checkable"
AXES = ("roll", "pitch", "yaw")
#: Largest normalised residual an explained element may leave. Measured on four autopilot
#: flights and the trimmed windows tests/test_loopcheck.py reads: at most 1.7e-3 (PX4's
#: pitch rate controller, its integral carried between 50 Hz samples), ArduPilot's gyro
#: low-pass 1e-3 (the EKF bias logged to 0.01 deg/s), every other element 1e-4 to 1e-8.
#: A gain 5 % off leaves 0.035-0.05; a cutoff 5 % off only 0.001-0.013, which the fit
#: tolerance catches.
RESIDUAL_MAX = 0.02
#: How far a fitted parameter may sit from the logged one, relative (a first-order cutoff
#: compared through its alpha). Measured fits agree to 4.5e-3 or better (ArduPilot's yaw
#: gyro cutoff on 0.75 s windows; 3e-4 on the whole flight), most to 1e-5; a parameter
#: 5 % off is outside.
FIT_TOLERANCE = 0.02
#: The same, absolute, for a gain logged as 0 (in the stack's own units).
_FLOOR = {"I": 1e-4, "D": 1e-6}
#: Steps a 40 Hz biquad at 250 Hz needs to forget its start (pole radius 0.49: 1e-6).
_SETTLE = 20
#: Seconds the same needs for ArduPilot's 20 Hz biquad at 1 kHz (pole radius 0.915).
_AP_GYRO_SETTLE_S = 0.15
#: Fewer samples than this leave an element unchecked.
_MIN_SAMPLES = 200
#: A held input (a setpoint, a bias estimate) older than this, us, is not taken: in a
#: trimmed log a window's first samples would otherwise hold the previous window's last.
_MAX_HOLD_US = 100_000
#: Another order of a step's work is taken when it explains the step this much better.
_RACE_GAIN = 10.0

_PX4_SRC = {
    "gyro": "src/modules/sensors/vehicle_angular_velocity/VehicleAngularVelocity.cpp "
            "(FilterAngularVelocity: math::LowPassFilter2p)",
    "rate": "src/lib/rate_control/rate_control.cpp (RateControl::update, updateIntegral)",
    "tq": "src/modules/mc_rate_control/MulticopterRateControl.cpp (_output_lpf_yaw)",
    "att": "src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp "
           "(AttitudeControl::update)",
    "order": "src/modules/mc_rate_control/MulticopterRateControl.cpp (Run: the latest "
             "vehicle_rates_setpoint); mc_att_control runs on vehicle_attitude",
}
_AP_SRC = {
    "pid": "libraries/AC_PID/AC_PID.cpp (AC_PID::update_all)",
    "i": "libraries/AC_PID/AC_PID.cpp (AC_PID::update_i)",
    "gyro": "libraries/AP_InertialSensor/AP_InertialSensor_Backend.cpp (LowPassFilter2p "
            "at the sensor rate)",
    "ang": "libraries/AC_AttitudeControl/AC_AttitudeControl.cpp "
           "(thrust_heading_rotation_angles, update_ang_vel_target_from_att_error)",
    "order": "ArduCopter/Copter.cpp (FAST_TASK order: ins, rate controller, motors, "
             "read_AHRS, update_flight_mode)",
}
Data = dict[str, dict[str, np.ndarray]]


@dataclass(frozen=True)
class ElementCheck:
    """One element of one axis of a stack's loop, checked against the stack's log.

    Parameters
    ----------
    stack : str
        "px4" or "ardupilot".
    element : str
        "gyro low-pass", "rate P", "rate I", "rate D", "yaw torque low-pass",
        "target low-pass", "error low-pass", "angle P" or "loop order".
    axis : str
        "roll", "pitch" or "yaw".
    source : str
        Where the element sits in the stack's source (path and function).
    parameter : str
        The parameter fitted: the stack's name, or ``angle_delay_steps`` for the loop order.
    residual_rel : float
        rms(prediction - logged output) / rms(logged output), the prediction made with
        the log's parameters (NaN when not checkable).
    fitted : float
        The parameter fitted from the data, in the parameter's unit (Hz for a cutoff,
        0 = no filter; steps for the loop order).
    logged : float
        The parameter as the log holds it; for the loop order, what the loop model assumes.
    verdict : str
        ``"explained"`` (residual within :data:`RESIDUAL_MAX` and fit within
        :data:`FIT_TOLERANCE`), ``"not explained"`` or ``"not checkable"``.
    note : str
        Samples used, and what the numbers need to be read.
    """

    stack: str
    element: str
    axis: str
    source: str
    parameter: str
    residual_rel: float
    fitted: float
    logged: float
    verdict: str
    note: str


# ---- shared -------------------------------------------------------------------------------
def _agrees(fitted: float, logged: float, floor: float = 0.0) -> bool:
    return abs(fitted - logged) <= FIT_TOLERANCE * abs(logged) + floor


def _check(stack: str, element: str, axis: str, source: str, parameter: str, resid: float,
           fitted: float, logged: float, note: str, agrees: bool | None = None
           ) -> ElementCheck:
    ok = _agrees(fitted, logged) if agrees is None else agrees
    verdict = EXPLAINED if resid <= RESIDUAL_MAX and ok else NOT_EXPLAINED
    return ElementCheck(stack, element, axis, source, parameter, resid, fitted, logged,
                        verdict, note)


def _unchecked(stack: str, element: str, axis: str, source: str, parameter: str,
               logged: float, why: str) -> ElementCheck:
    return ElementCheck(stack, element, axis, source, parameter, math.nan, math.nan, logged,
                        NOT_CHECKABLE, why)


def _rel(resid: np.ndarray, out: np.ndarray) -> float:
    """rms(resid) / rms(out); 0 when both are all zero (a term the stack does not run)."""
    if not out.size:
        return math.nan
    num, den = float(np.sqrt(np.mean(resid ** 2))), float(np.sqrt(np.mean(out ** 2)))
    return num / den if den > 0 else (0.0 if num == 0 else math.inf)


def _minimize(fun: Callable[[float], float], lo: float, hi: float) -> float:
    from scipy.optimize import minimize_scalar

    res = minimize_scalar(fun, bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-7 * (hi - lo)})
    return float(res.x)


def _slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares ``y = k x``."""
    den = float(np.dot(x, x))
    return float(np.dot(x, y)) / den if den > 0 else 0.0


def _hold(t_src: np.ndarray, t: np.ndarray, *, strict: bool = False,
          max_age_us: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Index of the latest source sample at (``strict``: before) each time, and which times
    have one no older than ``max_age_us``."""
    j = np.searchsorted(t_src, t, side="left" if strict else "right") - 1
    jc = np.clip(j, 0, max(len(t_src) - 1, 0))
    ok = j >= 0
    if len(t_src):
        ok &= t - t_src[jc] <= max_age_us
    return jc, ok


def _match(t_ref: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index into ``t_ref`` of the sample at each time of ``t``, and which have one."""
    pos = np.clip(np.searchsorted(t_ref, t), 0, max(len(t_ref) - 1, 0))
    return pos, (t_ref[pos] == t) if len(t_ref) else np.zeros(len(t), bool)


def _lp_alpha(cutoff_hz: float, dt_s: np.ndarray) -> np.ndarray:
    """``alpha = dt / (dt + 1 / (2 pi f))`` per step (PX4 ``AlphaFilter``, ArduPilot
    ``calc_lowpass_alpha_dt``); 1 (no filter) for a cutoff of 0."""
    if cutoff_hz <= 0:
        return np.ones_like(dt_s)
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


def _alpha_to_hz(alpha: float, dt_s: float) -> float:
    """The cutoff of ``alpha`` at step ``dt_s``; 0 (no filter) for alpha within 1e-4 of 1."""
    return 0.0 if alpha >= 1.0 - 1e-4 else alpha / ((1.0 - alpha) * 2.0 * math.pi * dt_s)


def _lowpass_runs(u: np.ndarray, y: np.ndarray, alpha: np.ndarray, runs: np.ndarray
                  ) -> np.ndarray:
    """``out += alpha (u - out)`` along each run (``runs[k]``: step k follows k-1 with its
    input known), each run started from the logged output ``y``."""
    out = y.copy()
    for k in np.flatnonzero(runs):
        out[k] = out[k - 1] + alpha[k] * (u[k] - out[k - 1])
    return out


def _biquad_runs(x: np.ndarray, starts: np.ndarray, num: list[float], den: list[float]
                 ) -> np.ndarray:
    """A biquad along each stretch of ``x`` (rows), started at rest on its first sample."""
    from scipy.signal import lfilter, lfilter_zi

    zi = lfilter_zi(num, den)
    out = np.empty_like(x)
    for s, e in zip(starts, np.r_[starts[1:], len(x)], strict=True):
        out[s:e] = lfilter(num, den, x[s:e], axis=0, zi=np.outer(zi, x[s]))[0]
    return out


def _candidates(preds: list[np.ndarray], y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample, the first of ``preds`` unless a later one explains ``y`` (rows) at least
    :data:`_RACE_GAIN` times better; the chosen prediction and which was chosen."""
    best, which = preds[0].copy(), np.zeros(len(y), int)
    err = np.linalg.norm(best - y, axis=1)
    for i, p in enumerate(preds[1:], 1):
        e = np.linalg.norm(p - y, axis=1)
        better = e * _RACE_GAIN < err
        best[better], which[better], err[better] = p[better], i, e[better]
    return best, which


# ---- quaternions, Hamilton [w, x, y, z], one per row ----------------------------------------
def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.column_stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _qinv(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _canon(q: np.ndarray) -> np.ndarray:
    return np.where(q[:, :1] < 0, -q, q)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return _qmul(_qmul(q, np.column_stack([np.zeros(len(v)), v])), _qinv(q))[:, 1:]


def _dcm_z(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x),
                            w * w - x * x - y * y + z * z])


def _rotvec(q: np.ndarray) -> np.ndarray:
    q = _canon(q)
    s = np.linalg.norm(q[:, 1:], axis=1)
    k = np.where(s > 1e-12, 2.0 * np.arctan2(s, q[:, 0]) / np.maximum(s, 1e-300), 2.0)
    return q[:, 1:] * k[:, None]


def _q_from_euler(rpy: np.ndarray) -> np.ndarray:
    c, s = np.cos(rpy / 2), np.sin(rpy / 2)
    (cr, cp, cy), (sr, sp, sy) = c.T, s.T
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])
