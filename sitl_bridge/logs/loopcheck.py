"""Each element of a stack's attitude loop, checked open-loop against the stack's own log.

The loop model (:class:`mavquad.stackloop.AxisLoop`, filled for PX4 by
:mod:`mavquad.stockloop`) assumes, per axis, a chain of elements: a gyro low-pass, a rate
PID with its filters, an output low-pass, an angle P and a loop order. Where the stack logs
both sides of an element, the logged input goes through the element as the stack's source
computes it, with the log's own parameters, and the prediction is compared with the logged
output. Each :class:`ElementCheck` gives the normalised residual (rms residual / rms
output), the parameter fitted from the data beside the logged one, and a verdict.

PX4 v1.17 (ULog, SDLOG_PROFILE's high-rate topics; SIH lockstep at 250 Hz):

* gyro low-pass ``IMU_GYRO_CUTOFF``: ``sensor_gyro`` is logged at 1 Hz only, so the raw
  input is ``sensor_combined.gyro_rad``, VehicleIMU's trapezoidal integral
  (``src/modules/sensors/Integrator.hpp``) ``(g[k] + g[k-1]) / 2`` when one gyro sample
  makes one integral (``gyro_integral_dt``, checked). The Butterworth numerator
  ``b0 (1 + z^-1)^2`` holds that average: ``biquad(g) = 2 b0 (1 + z^-1) / A(z)`` of it,
  exactly. Output ``vehicle_angular_velocity.xyz``, less ``estimator_sensor_bias``.
* rate controller: ``K (P e + I int e - D xyz_derivative) + FF sp``, ``e = sp - rate``, the
  yaw torque through ``MC_YAW_TQ_CUTOFF``'s first-order low-pass; the integral is
  ``rate_ctrl_status`` (50 Hz) carried forward by the increments.
* angle P: PX4's quaternion law (reduced attitude, yaw weight, yaw feed-forward) from the
  attitude and its setpoint to ``vehicle_rates_setpoint``.
* loop order: the attitude sample each rate setpoint used, plus the rate setpoint each
  torque used, in steps (``AxisLoop.angle_delay_steps``).

ArduPilot 4.7 (DataFlash, ``LOG_BITMASK`` ATTITUDE_FAST and PID; 400 Hz):
``PIDR/PIDP/PIDY`` against ``RATE`` and ``ANG`` (``AC_PID::update_all``): the target
low-pass ``FLTT`` on the previous tick's ``RATE.*Des``, the error low-pass ``FLTE``,
``P = kP Err``, the integral (this tick's error, before the output), the D term, the angle
loop (``sqrt_controller`` on the thrust-vector / heading error) and the loop order; the gyro
low-pass ``INS_GYRO_FILTER`` from the raw gyro (``GYR``, ``LOG_BITMASK`` bit 19) to
``PIDx.Act``; IMU logs only the filtered gyro, at 25 Hz.

Lockstep stamps every topic of a step with one time, so "before" means an earlier step.
PX4's work queues do not always run in one order within a step: a step that another order
explains at least :data:`_RACE_GAIN` times better is scored with it, and counted in the note.
"""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LogError, LogFormatError
from .detect import FORMAT_NAMES, detect_format

__all__ = ["ElementCheck", "check_loop_elements", "RESIDUAL_MAX", "FIT_TOLERANCE",
           "EXPLAINED", "NOT_EXPLAINED", "NOT_CHECKABLE"]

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


# ---- PX4 ----------------------------------------------------------------------------------
#: Topics each group of PX4 elements reads (instance 0).
_PX4_NEEDS = {
    "gyro": ("sensor_combined", "vehicle_angular_velocity"),
    "rate": ("vehicle_rates_setpoint", "vehicle_angular_velocity", "vehicle_torque_setpoint"),
    "att": ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_rates_setpoint"),
}
_PX4_OPTIONAL = ("estimator_sensor_bias", "rate_ctrl_status", "vehicle_land_detected",
                 "actuator_armed")
_PX4_RATE = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")
_PX4_ANGLE = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
_PX4_INT_LIM = ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")
#: RateControl::updateIntegral shrinks I for large errors: 1 - (e / radians(400))^2.
_PX4_I_SHRINK_RAD_S = math.radians(400.0)
#: SDLOG_PROFILE's high-rate bit: the loop topics logged as published.
_SDLOG_HIGH_RATE = 16


def _read_ulog(p: Path) -> tuple[Data, dict[str, float]]:
    """Instance 0 of the topics the checks read, and the parameters in force at arming
    (the initial values with the changes logged before it, as :mod:`.ulog` reads them)."""
    from pyulog import ULog

    topics = sorted({t for ts in _PX4_NEEDS.values() for t in ts} | set(_PX4_OPTIONAL))
    try:
        with open(p, "rb") as fh, contextlib.redirect_stdout(io.StringIO()):  # pyulog prints
            ulog = ULog(fh, topics, disable_str_exceptions=True)  # its warnings
    except OSError as exc:
        raise LogFormatError(f"{p}: cannot read: {exc.strerror}") from None
    except Exception as exc:  # noqa: BLE001 - pyulog raises bare Exception, struct.error, ...
        raise LogFormatError(f"{p}: not a readable PX4 ULog: {type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'no detail'}"
                             ) from None
    data = {d.name: {k: np.asarray(v) for k, v in d.data.items()}
            for d in ulog.data_list if d.multi_id == 0}
    params = {k: float(v) for k, v in ulog.initial_parameters.items()}
    armed = data.get("actuator_armed", {})
    on = np.flatnonzero(armed.get("armed", np.zeros(0)) > 0)
    armed_us = int(armed["timestamp"][on[0]]) if on.size else None
    for t_us, name, value in ulog.changed_parameters:
        if armed_us is None or t_us <= armed_us:
            params[str(name)] = float(value)
    return data, params


def _px4_flying(data: Data, t_us: np.ndarray) -> np.ndarray:
    """Armed and not landed at each time (everything where the log says neither)."""
    ok = np.ones(t_us.shape, bool)
    for topic, field, flying in (("actuator_armed", "armed", True),
                                 ("vehicle_land_detected", "landed", False)):
        d = data.get(topic)
        if d is not None and field in d and d["timestamp"].size:
            j, seen = _hold(d["timestamp"].astype(np.int64), t_us)
            ok &= seen & ((d[field][j] > 0) == flying)
    return ok


def _px4_step_us(data: Data) -> int:
    """The loop's step, us: the finest median interval of the topics published each step."""
    steps = [float(np.median(np.diff(data[k].get("timestamp_sample", data[k]["timestamp"]))))
             for k in ("sensor_combined", "vehicle_attitude", "vehicle_angular_velocity",
                       "vehicle_torque_setpoint") if k in data and data[k]["timestamp"].size > 2]
    return int(min(steps)) if steps else 4000


def _px4_sparse(data: Data, step_us: int, topics: tuple[str, ...]) -> str:
    """Which of ``topics`` the logger kept only every few steps ('' when none)."""
    rates = [(k, float(np.median(np.diff(data[k]["timestamp"])))) for k in topics
             if data[k]["timestamp"].size > 2]
    return "; ".join(f"{k} logged at {1e6 / med:.0f} Hz" for k, med in rates
                     if med > 1.5 * step_us)


def _vec(d: dict[str, np.ndarray], fmt: str, n: int = 3) -> np.ndarray:
    return np.column_stack([d[fmt.format(i)] for i in range(n)]).astype(float)


def _px4_gyro(data: Data, params: Mapping[str, float]) -> list[ElementCheck]:
    from mavquad.stackloop import butterworth_biquad

    sc, av = data["sensor_combined"], data["vehicle_angular_velocity"]
    logged, src = params.get("IMU_GYRO_CUTOFF", math.nan), _PX4_SRC["gyro"]
    t_in = sc["timestamp"].astype(np.int64)
    step_us = _px4_step_us(data)
    rate_hz = 1e6 / step_us
    integ = float(np.median(sc.get("gyro_integral_dt", np.full(2, step_us))))
    why = ""
    if abs(integ - step_us) > 0.05 * step_us:
        why = (f"sensor_combined integrates {integ:.0f} us of gyro per sample, not one "
               f"{step_us} us sample: the raw gyro is not recoverable")
    elif float(np.median(np.diff(t_in))) > 1.5 * step_us:
        why = "sensor_combined is not logged every step"
    x = _vec(sc, "gyro_rad[{}]")
    pos, have = _match(av["timestamp_sample"].astype(np.int64), t_in)
    y = _vec(av, "xyz[{}]")[pos]
    scored = have & _px4_flying(data, t_in)
    bias, bias_note = np.zeros_like(x), "no estimator_sensor_bias: bias taken as 0"
    eb = data.get("estimator_sensor_bias")
    if eb is not None and eb["timestamp"].size:
        j, seen = _hold(eb["timestamp"].astype(np.int64), t_in, max_age_us=_MAX_HOLD_US)
        bias, bias_note = _vec(eb, "gyro_bias[{}]")[j], "less estimator_sensor_bias (held)"
        scored &= seen
    starts = np.r_[0, np.flatnonzero(np.diff(t_in) != step_us) + 1]
    for s in starts:
        scored[s:s + _SETTLE] = False
    n = int(scored.sum())
    if not why and n < _MIN_SAMPLES:
        why = f"only {n} gyro samples in flight"
    if why:
        return [_unchecked("px4", "gyro low-pass", a, src, "IMU_GYRO_CUTOFF", logged, why)
                for a in AXES]

    def predict(cutoff_hz: float) -> np.ndarray:
        (b0, _, _), (a1, a2) = butterworth_biquad(cutoff_hz, rate_hz)
        return _biquad_runs(x, starts, [2.0 * b0, 2.0 * b0], [1.0, a1, a2]) - bias

    base = predict(logged) if 0 < logged < rate_hz / 2 else np.full_like(y, math.inf)
    checks = []
    for axis, name in enumerate(AXES):
        def cost(f: float, axis: int = axis) -> float:
            return float(np.mean((predict(f)[scored, axis] - y[scored, axis]) ** 2))

        fitted = _minimize(cost, 1.0, 0.45 * rate_hz)
        checks.append(_check(
            "px4", "gyro low-pass", name, src, "IMU_GYRO_CUTOFF",
            _rel(base[scored, axis] - y[scored, axis], y[scored, axis]), fitted, logged,
            f"{n} samples at {rate_hz:g} Hz; sensor_combined.gyro_rad (each the trapezoid "
            f"of two gyro samples) through the biquad, {bias_note}"))
    return checks


def _px4_integral(data: Data, t: np.ndarray, inc: np.ndarray, inc_known: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The rate integral before each step's update, (n, 3): the latest ``rate_ctrl_status``
    sample at or before the step before, carried forward by the increments; and which
    steps it is known for (every increment since that sample known)."""
    rc, n = data.get("rate_ctrl_status"), len(t)
    if rc is None or not rc["timestamp"].size:
        return np.zeros((n, 3)), np.zeros(n, bool)
    vals = np.column_stack([rc[f"{a}speed_integ"] for a in AXES]).astype(float)
    pos, have = _match(t, rc["timestamp"].astype(np.int64))
    anchor = np.full(n, -1)
    anchor[pos[have]] = np.flatnonzero(have)
    last = np.maximum.accumulate(np.where(anchor >= 0, np.arange(n), -1))
    prev_raw = np.r_[-1, last[:-1]]
    prev, k1 = np.maximum(prev_raw, 0), np.maximum(np.arange(n) - 1, 0)
    c, bad = np.cumsum(inc, axis=0), np.cumsum(~inc_known)
    known = (prev_raw >= 0) & (bad[k1] == bad[prev])
    return np.where(known[:, None], vals[anchor[prev]] + c[k1] - c[prev], 0.0), known


def _px4_rate(data: Data, params: Mapping[str, float]
              ) -> tuple[list[ElementCheck], np.ndarray | None]:
    """Rate P, D and I per axis and the yaw torque low-pass; and, per scored step, the age
    in steps of the rate setpoint the torque used (None when not checkable)."""
    tq, av, rs = (data[k] for k in ("vehicle_torque_setpoint", "vehicle_angular_velocity",
                                    "vehicle_rates_setpoint"))
    step_us = _px4_step_us(data)
    sparse = _px4_sparse(data, step_us, ("vehicle_torque_setpoint", "vehicle_rates_setpoint"))
    if sparse:
        return _px4_rate_unchecked(params, f"{sparse}, not every {1e6 / step_us:g} Hz step: "
                                   f"the setpoint each torque used is not in the log "
                                   f"(SDLOG_PROFILE's high-rate topics log every step)"), None
    t, t_pub = tq["timestamp_sample"].astype(np.int64), tq["timestamp"].astype(np.int64)
    pos, have = _match(av["timestamp_sample"].astype(np.int64), t)
    rate, acc = _vec(av, "xyz[{}]")[pos], np.zeros((len(t), 3))
    if "xyz_derivative[0]" in av:
        acc = _vec(av, "xyz_derivative[{}]")[pos]
    y = _vec(tq, "xyz[{}]")
    t_rs, sp_all = rs["timestamp"].astype(np.int64), np.column_stack(
        [rs[a] for a in AXES]).astype(float)
    j, seen = _hold(t_rs, t_pub, strict=True)  # published before this torque: a step before
    j_new = np.minimum(j + 1, len(t_rs) - 1)  # published on this torque's own step
    j_new = np.where(t_rs[j_new] <= t_pub, j_new, j)
    # a step whose setpoint of the step before is not logged used one not in the log
    known_in = have & seen & (t_rs[j] == t - step_us)
    follows = np.r_[False, np.diff(t) == step_us]
    dt = np.clip(np.r_[step_us, np.diff(t)] * 1e-6, 0.000125, 0.02)
    k_gain = np.array([params.get(f"{r}_K", 1.0) for r in _PX4_RATE])
    gain = {g: k_gain * [params.get(f"{r}_{g}", 0.0) for r in _PX4_RATE] for g in "PID"}
    ff = np.array([params.get(f"{r}_FF", 0.0) for r in _PX4_RATE])
    cut = params.get("MC_YAW_TQ_CUTOFF", 0.0)
    alpha = _lp_alpha(cut, dt)
    e = sp_all[j] - rate
    shrink = np.maximum(0.0, 1.0 - (e / _PX4_I_SHRINK_RAD_S) ** 2)
    inc_known = known_in & follows
    integ, known = _px4_integral(data, t, gain["I"] * shrink * e * dt[:, None], inc_known)
    if not gain["I"].any():
        known[:] = True
    runs = follows & known_in & known  # the yaw filter's own input known since the step before
    ok = known_in & known & _px4_flying(data, t)
    u_log = y.copy()  # the controller's output before the yaw filter: the filter inverted
    u_log[runs, 2] = (y[runs, 2] - (1 - alpha[runs]) * y[np.flatnonzero(runs) - 1, 2]) \
        / alpha[runs]
    ok &= runs | (alpha == 1)

    def law(sp: np.ndarray) -> np.ndarray:
        return gain["P"] * (sp - rate) + integ - gain["D"] * acc + ff * sp

    u, which = _candidates([law(sp_all[j]), law(sp_all[j_new])], u_log)
    sp = np.where(which[:, None] == 1, sp_all[j_new], sp_all[j])
    pred = u.copy()
    pred[:, 2] = _lowpass_runs(u[:, 2], y[:, 2], alpha, runs)
    n = int(ok.sum())
    if n < _MIN_SAMPLES:
        return _px4_rate_unchecked(params, f"only {n} steps in flight with their rate "
                                   f"setpoint and integral known"), None
    order = (f"the torque took the rate setpoint of the step before on "
             f"{int(np.sum(which[ok] == 0))} steps, of its own step on "
             f"{int(np.sum(which[ok] == 1))}")
    checks = []
    for axis, name in enumerate(AXES):
        resid = _rel((pred - y)[ok, axis], y[ok, axis])
        a = np.column_stack([(sp - rate)[ok, axis], -acc[ok, axis]])
        kp, kd = np.linalg.lstsq(a, (u_log - integ - ff * sp)[ok, axis], rcond=None)[0]
        note = f"{n} steps, K = {k_gain[axis]:g}; {order}"
        for element, g, fit in (("rate P", "P", kp), ("rate D", "D", kd)):
            logged = gain[g][axis]
            checks.append(_check("px4", element, name, _PX4_SRC["rate"],
                                 f"{_PX4_RATE[axis]}_{g}", resid, fit / k_gain[axis],
                                 logged / k_gain[axis], note,
                                 _agrees(fit, logged, _FLOOR.get(g, 0.0))))
        checks.append(_px4_i_check(axis, data, t, shrink * e * dt[:, None], inc_known, ok,
                                   gain["I"][axis], k_gain[axis], resid,
                                   params.get(_PX4_INT_LIM[axis], math.inf)))
    m = ok & runs if cut > 0 else ok
    if m.sum() >= _MIN_SAMPLES:
        def cost(al: float) -> float:
            p = _lowpass_runs(u[:, 2], y[:, 2], np.full(len(t), al), runs)
            return float(np.mean((p - y[:, 2])[m] ** 2))

        a_fit, a_log = _minimize(cost, 1e-3, 1.0), float(np.median(alpha[m]))
        checks.append(_check(
            "px4", "yaw torque low-pass", "yaw", _PX4_SRC["tq"], "MC_YAW_TQ_CUTOFF",
            _rel((pred - y)[m, 2], y[m, 2]), _alpha_to_hz(a_fit, step_us * 1e-6), cut,
            f"{int(m.sum())} steps; alpha fitted {a_fit:.5f}, from the parameter "
            f"{a_log:.5f} (alpha = T / (T + 1 / (2 pi f)); 1 = no filter)",
            abs(a_fit - a_log) <= FIT_TOLERANCE * a_log))
    return checks, np.where(which[ok] == 1, 0, 1)


def _px4_rate_unchecked(params: Mapping[str, float], why: str) -> list[ElementCheck]:
    return [_unchecked("px4", el, a, _PX4_SRC["rate"], f"{r}_{g}",
                       params.get(f"{r}_{g}", math.nan), why)
            for a, r in zip(AXES, _PX4_RATE, strict=True)
            for el, g in (("rate P", "P"), ("rate D", "D"), ("rate I", "I"))] + [
        _unchecked("px4", "yaw torque low-pass", "yaw", _PX4_SRC["tq"], "MC_YAW_TQ_CUTOFF",
                   params.get("MC_YAW_TQ_CUTOFF", math.nan), why)]


def _px4_i_check(axis: int, data: Data, t: np.ndarray, grow: np.ndarray,
                 inc_known: np.ndarray, ok: np.ndarray, gain_i: float, k_axis: float,
                 resid: float, lim: float) -> ElementCheck:
    """The rate I gain from the logged integral's growth between its (50 Hz) samples,
    against ``K I (1 - (e / 400 deg/s)^2) e dt``."""
    par, name = f"{_PX4_RATE[axis]}_I", AXES[axis]
    rc, logged = data.get("rate_ctrl_status"), gain_i / k_axis
    if rc is None or rc["timestamp"].size < 3:
        return _unchecked("px4", "rate I", name, _PX4_SRC["rate"], par, logged,
                          "no rate_ctrl_status in the log")
    pos, have = _match(t, rc["timestamp"].astype(np.int64))
    idx, val = pos[have], rc[f"{name}speed_integ"].astype(float)[have]
    c, bad = np.cumsum(grow[:, axis]), np.cumsum(~inc_known)
    good = (bad[idx[1:]] == bad[idx[:-1]]) & ok[idx[1:]]
    if gain_i:  # leave out what the integral limit clipped
        good &= np.abs(val[1:]) < 0.999 * lim
    if good.sum() < 10:
        return _unchecked("px4", "rate I", name, _PX4_SRC["rate"], par, logged,
                          f"only {int(good.sum())} integral samples with every step between "
                          f"them known")
    x, dv = (c[idx[1:]] - c[idx[:-1]])[good], np.diff(val)[good]
    return _check("px4", "rate I", name, _PX4_SRC["rate"], par, _rel(dv - gain_i * x, dv),
                  _slope(x, dv) / k_axis, logged,
                  f"{int(good.sum())} growths of rate_ctrl_status between its samples; the "
                  f"integral it carries forward enters the torque, whose residual is rate "
                  f"P's ({resid:.2g})", _agrees(_slope(x, dv), gain_i, _FLOOR["I"]))


def _px4_eq(q: np.ndarray, qd: np.ndarray, yaw_w: float) -> np.ndarray:
    """``2 imag(q_e)`` of ``AttitudeControl::update``: the reduced (tilt first) desired
    attitude with its yaw part scaled by ``MC_YAW_WEIGHT``."""
    v1, v2 = _dcm_z(q), _dcm_z(qd)
    q_red = np.column_stack([np.sum(v1 * v2, 1) + np.sqrt(np.sum(v1 * v1, 1) *
                                                          np.sum(v2 * v2, 1)), np.cross(v1, v2)])
    qd_red = _qmul(q_red / np.linalg.norm(q_red, axis=1, keepdims=True), q)
    q_mix = _canon(_qmul(_qinv(qd_red), qd))
    zero = np.zeros(len(q))
    q_yaw = np.column_stack([np.cos(yaw_w * np.arccos(np.clip(q_mix[:, 0], -1, 1))), zero,
                             zero, np.sin(yaw_w * np.arcsin(np.clip(q_mix[:, 3], -1, 1)))])
    return 2.0 * _canon(_qmul(_qinv(q), _qmul(qd_red, q_yaw)))[:, 1:]


def _px4_attitude(data: Data, params: Mapping[str, float], rate_age: np.ndarray | None
                  ) -> list[ElementCheck]:
    """Angle P per axis, and the loop order."""
    at, asp, rs = (data[k] for k in _PX4_NEEDS["att"])
    step_us = _px4_step_us(data)
    profile = int(params.get("SDLOG_PROFILE", _SDLOG_HIGH_RATE))
    why = _px4_sparse(data, step_us, ("vehicle_attitude",))
    if not why and not profile & _SDLOG_HIGH_RATE:
        why = (f"SDLOG_PROFILE {profile} lacks the high-rate topics (bit 16): "
               f"vehicle_attitude_setpoint is logged at the logger's interval, not as "
               f"published")
    t_rs, t_at = rs["timestamp"].astype(np.int64), at["timestamp_sample"].astype(np.int64)
    t_asp = asp["timestamp"].astype(np.int64)
    q_all, qd_all = _vec(at, "q[{}]", 4), _vec(asp, "q_d[{}]", 4)
    y = np.column_stack([rs[a] for a in AXES]).astype(float)
    yaw_w = min(max(params.get("MC_YAW_WEIGHT", 0.4), 0.0), 1.0)
    p_log = np.array([params.get(n, math.nan) for n in _PX4_ANGLE])
    w_div = np.array([1.0, 1.0, yaw_w if yaw_w > 1e-4 else 1.0])
    limit = np.radians([params.get(f"{r}_MAX", 1e4) for r in _PX4_RATE])
    js, ok = _hold(t_asp, t_rs, strict=True, max_age_us=_MAX_HOLD_US)
    js_new = np.minimum(js + 1, len(t_asp) - 1)  # a setpoint of the rate setpoint's own step
    js_new = np.where(t_asp[js_new] <= t_rs, js_new, js)
    move = np.nan_to_num(asp.get("yaw_sp_move_rate", np.zeros(len(t_asp))).astype(float))
    good_q = np.isfinite(qd_all).all(axis=1) & (np.linalg.norm(qd_all, axis=1) > 0.5)
    ok &= _px4_flying(data, t_rs) & good_q[js] & good_q[js_new]
    if "quat_reset_counter" in at:  # EKF2 rotated its attitude: mc_att_control rotates the
        # setpoint it holds by delta_q_reset, which the logged setpoint does not show
        for t_reset in at["timestamp"][np.flatnonzero(np.diff(at["quat_reset_counter"])) + 1]:
            ok &= ~((t_rs >= int(t_reset)) & (t_rs <= int(t_reset) + 2 * step_us))
    cands, eqs, ffs = [], [], []
    for lag in range(3):  # the attitude of the rate setpoint's step, of one before, two
        ia, seen = _hold(t_at, t_rs - lag * step_us)
        ok &= seen & (t_at[ia] == t_rs - lag * step_us)
        q = q_all[ia]
        for k in (js, js_new):  # the attitude setpoint before the rate setpoint's step, of it
            eq, ff = _px4_eq(q, qd_all[k], yaw_w), _dcm_z(_qinv(q)) * move[k, None]
            cands.append(np.clip(eq * p_log / w_div + ff, -limit, limit))
            eqs.append(eq)
            ffs.append(ff)
    n = int(ok.sum())
    if not why and n < _MIN_SAMPLES:
        why = f"only {n} rate setpoints with their attitude and setpoint logged, in flight"
    if why:
        model = _px4_model_delay(params)
        return [_unchecked("px4", "angle P", a, _PX4_SRC["att"], _PX4_ANGLE[i], p_log[i], why)
                for i, a in enumerate(AXES)] + [
            _unchecked("px4", "loop order", a, _PX4_SRC["order"], "angle_delay_steps",
                       model[i], why) for i, a in enumerate(AXES)]
    pred, which = _candidates([c[ok] for c in cands], y[ok])
    eq = np.choose(which[:, None], [e[ok] for e in eqs])
    ff = np.choose(which[:, None], [f[ok] for f in ffs])
    yy, att_age = y[ok], which // 2
    checks = []
    for i, name in enumerate(AXES):
        free = np.abs(yy[:, i]) < 0.999 * limit[i]
        fit = _slope(eq[free, i], (yy - ff)[free, i]) * w_div[i]
        checks.append(_check(
            "px4", "angle P", name, _PX4_SRC["att"], _PX4_ANGLE[i],
            _rel(pred[:, i] - yy[:, i], yy[:, i]), fit, float(p_log[i]),
            f"{n} rate setpoints; PX4's quaternion law (yaw weight {yaw_w:g}, yaw "
            f"feed-forward), errors up to {float(np.max(np.abs(eq[:, i]))):.2f} rad; the "
            f"attitude of the setpoint's own step, one and two before on "
            f"{'/'.join(str(int(np.sum(att_age == k))) for k in range(3))} steps, an "
            f"attitude setpoint of its own step on {int(np.sum(which % 2))}"))
    return checks + _px4_order(params, att_age, rate_age, max(c.residual_rel for c in checks))


def _px4_model_delay(params: Mapping[str, float]) -> list[float]:
    from mavquad.stockloop import stack_loop

    model = stack_loop("px4", params)
    return [float(model.axis_loop(i).angle_delay_steps) for i in range(3)]


def _px4_order(params: Mapping[str, float], att_age: np.ndarray, rate_age: np.ndarray | None,
               resid: float) -> list[ElementCheck]:
    model = _px4_model_delay(params)
    if rate_age is None or not rate_age.size:
        return [_unchecked("px4", "loop order", a, _PX4_SRC["order"], "angle_delay_steps",
                           model[i], "the rate setpoint each torque used is not in the log")
                for i, a in enumerate(AXES)]
    a_vals, a_n = np.unique(att_age, return_counts=True)
    r_vals, r_n = np.unique(rate_age, return_counts=True)
    fitted = float(a_vals[np.argmax(a_n)] + r_vals[np.argmax(r_n)])
    note = (f"steps by which the attitude a rate setpoint used is older than its own: "
            f"{dict(zip(a_vals.tolist(), a_n.tolist(), strict=True))}; steps by which the "
            f"rate setpoint a torque used is older: "
            f"{dict(zip(r_vals.tolist(), r_n.tolist(), strict=True))}; fitted = the two "
            f"commonest; 'logged' = mavquad.stockloop's AxisLoop.angle_delay_steps")
    return [_check("px4", "loop order", a, _PX4_SRC["order"], "angle_delay_steps", resid,
                   fitted, model[i], note, fitted == model[i]) for i, a in enumerate(AXES)]


def _check_px4(p: Path, override: Mapping[str, float] | None) -> list[ElementCheck]:
    data, params = _read_ulog(p)
    params.update(override or {})
    missing = {g: [t for t in topics if t not in data or not data[t]["timestamp"].size]
               for g, topics in _PX4_NEEDS.items()}
    if all(missing.values()):
        absent = sorted({t for ts in missing.values() for t in ts})
        raise LogError(f"{p}: no loop element can be checked: the log has no "
                       f"{', '.join(absent)} (SDLOG_PROFILE's high-rate topics)")

    def skip(group: str, elements: tuple[str, ...], pars: tuple[str, ...]) -> list[ElementCheck]:
        why = f"the log has no {', '.join(missing[group])}"
        src = _PX4_SRC[group]
        return [_unchecked("px4", el, a, src, par, params.get(par, math.nan), why)
                for el in elements for a, par in zip(AXES, pars, strict=True)]

    checks = skip("gyro", ("gyro low-pass",), ("IMU_GYRO_CUTOFF",) * 3) \
        if missing["gyro"] else _px4_gyro(data, params)
    age = None
    if missing["rate"]:
        checks += skip("rate", ("rate P",), tuple(f"{r}_P" for r in _PX4_RATE))
    else:
        rate_checks, age = _px4_rate(data, params)
        checks += rate_checks
    checks += skip("att", ("angle P",), _PX4_ANGLE) if missing["att"] \
        else _px4_attitude(data, params, age)
    return checks


# ---- ArduPilot ----------------------------------------------------------------------------
_AP_PID = ("PIDR", "PIDP", "PIDY")
_AP_AX = ("RLL", "PIT", "YAW")
_AP_DES = ("RDes", "PDes", "YDes")
_AP_NEEDS = {"pid": ("PIDR", "PIDP", "PIDY", "RATE", "ANG"), "gyro": ("GYR", "PIDR")}
_AP_READ = frozenset({"PIDR", "PIDP", "PIDY", "RATE", "ANG", "GYR", "IMU", "XKF1", "ARM",
                      "EV", "PARM"})
#: AC_AttitudeControl.h: the angle loop's acceleration limits (ATC_ACCEL_*_MAX / 2) are
#: clamped to these, rad/s^2 (roll, pitch, yaw).
_AP_ACCEL_CLAMP = ((math.radians(40.0), math.radians(720.0)),
                   (math.radians(40.0), math.radians(720.0)),
                   (math.radians(10.0), math.radians(120.0)))
_AP_EV_ARMED, _AP_EV_DISARMED, _AP_EV_LANDED, _AP_EV_FLYING = 10, 11, 18, 28
#: PID log flags (AP_Logger Write_PID): bit 0 the output limit, bit 3 the integrator set.
_AP_FLAG_LIMIT, _AP_FLAG_I_SET = 1, 8
#: Loop periods between the attitude a rate target is computed from and the gyro the rate
#: PID uses: ArduCopter's FAST_TASK order as ../shared/sitl/LOOPS.md reads it (the loop
#: model, mavquad.stockloop, has no ArduPilot loop to ask).
_AP_ORDER_DOC = 1.0


def _read_dataflash(p: Path) -> tuple[Data, dict[str, float]]:
    """The records the checks read, and the parameters in force at arming."""
    from pymavlink import DFReader

    rows: dict[str, list[list[float]]] = {}
    names: dict[str, list[str]] = {}
    parm: list[tuple[float, str, float]] = []
    events: list[tuple[float, int]] = []
    try:
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            r = DFReader.DFReader_binary(str(p), zero_time_base=False)
            while (m := r.recv_match(type=set(_AP_READ))) is not None:
                kind = m.get_type()
                if kind == "PARM":
                    parm.append((float(getattr(m, "TimeUS", 0)), str(m.Name), float(m.Value)))
                elif kind == "ARM":
                    events.append((float(m.TimeUS),
                                   _AP_EV_ARMED if m.ArmState else _AP_EV_DISARMED))
                elif kind == "EV":
                    events.append((float(m.TimeUS), int(m.Id)))
                elif kind in _AP_READ:
                    cols = names.setdefault(kind, m.get_fieldnames())
                    rows.setdefault(kind, []).append([float(getattr(m, c)) for c in cols])
            r.close()
    except Exception as exc:  # noqa: BLE001 - DFReader raises whatever its parsing meets
        raise LogFormatError(f"{p}: not a readable ArduPilot DataFlash log: "
                             f"{type(exc).__name__}") from None
    data = {k: dict(zip(names[k], np.asarray(v, dtype=float).T, strict=True))
            for k, v in rows.items()}
    data["_events"] = {"t": np.array([t for t, _ in events]),
                       "id": np.array([ev for _, ev in events], dtype=int)}
    arms = [t for t, ev in events if ev == _AP_EV_ARMED]
    params: dict[str, float] = {}
    for t_us, name, value in sorted(parm, key=lambda x: x[0]):
        if not arms or t_us <= arms[0] or name not in params:
            params[name] = value
    return data, params


def _ap_flying(data: Data, t_us: np.ndarray) -> np.ndarray:
    """Armed and not landed (ARM / EV records) at each time; everything where none say."""
    ev, ok = data["_events"], np.ones(t_us.shape, bool)
    for on_id, off_id in ((_AP_EV_ARMED, _AP_EV_DISARMED), (_AP_EV_FLYING, _AP_EV_LANDED)):
        sel = np.isin(ev["id"], (on_id, off_id))
        if sel.any():
            order = np.argsort(ev["t"][sel], kind="stable")
            j, seen = _hold(ev["t"][sel][order], t_us)
            ok &= seen & (ev["id"][sel][order][j] == on_id)
    return ok


class _Ticks:
    """The loop's ticks (PIDR times): each record's row at each tick, the tick's dt
    (ANG.Dt, the last loop time the controllers take), whether the tick follows the one
    before it in the log, and whether the vehicle flies."""

    def __init__(self, data: Data) -> None:
        self.data = data
        self.t = data["PIDR"]["TimeUS"]
        self.rows, self.have = {}, np.ones(len(self.t), bool)
        for kind in ("PIDP", "PIDY", "RATE", "ANG"):
            self.rows[kind], ok = _match(data[kind]["TimeUS"], self.t)
            self.have &= ok
        self.dt = data["ANG"]["Dt"][self.rows["ANG"]]
        step = np.r_[np.inf, np.diff(self.t)]
        self.follows = np.r_[False, self.have[:-1]] & self.have & \
            (np.abs(step - self.dt * 1e6) < 0.25 * self.dt * 1e6)
        self.flying = _ap_flying(data, self.t) & self.have
        self.prev = np.r_[0, np.arange(len(self.t) - 1)]

    def col(self, kind: str, name: str) -> np.ndarray:
        v = self.data[kind][name]
        return v if kind == "PIDR" else v[self.rows[kind]]

    def back(self, lag: int) -> tuple[np.ndarray, np.ndarray]:
        """Index of the tick ``lag`` before each, and which ticks have it in the log."""
        ok = np.ones(len(self.t), bool)
        for b in range(lag):
            ok &= np.r_[np.zeros(b, bool), self.follows[:len(self.t) - b]]
        return np.maximum(np.arange(len(self.t)) - lag, 0), ok


def _first_order(element: str, axis: str, parameter: str, u: np.ndarray,
                 y_prev: np.ndarray, y: np.ndarray, dt: np.ndarray, logged_hz: float,
                 dt_ref: float, note: str) -> ElementCheck:
    """``y = y_prev + alpha (u - y_prev)`` with the filter's state logged (``y_prev``): the
    residual with the logged cutoff; the cutoff fitted through alpha at ``dt_ref``."""
    def pred(hz: float) -> np.ndarray:
        return y_prev + _lp_alpha(hz, dt) * (u - y_prev)

    def cost(a_ref: float) -> float:
        return float(np.mean((pred(_alpha_to_hz(a_ref, dt_ref)) - y) ** 2))

    a_fit = _minimize(cost, 1e-3, 1.0)
    a_log = float(_lp_alpha(logged_hz, np.array([dt_ref]))[0])
    return _check("ardupilot", element, axis, _AP_SRC["pid"], parameter,
                  _rel(pred(logged_hz) - y, y), _alpha_to_hz(a_fit, dt_ref), logged_hz,
                  f"{note}; alpha at {1 / dt_ref:g} Hz fitted {a_fit:.5f}, from the parameter "
                  f"{a_log:.5f} (1 = no filter)", abs(a_fit - a_log) <= FIT_TOLERANCE * a_log)


def _ap_pid(tk: _Ticks, params: Mapping[str, float]) -> tuple[list[ElementCheck], int | None]:
    """Target and error low-passes, P, I and D per axis; and the target's age in ticks."""
    dt, prev, dt_ref = tk.dt, tk.prev, 1.0 / params.get("SCHED_LOOP_RATE", 400.0)
    checks, lags = [], []
    for axis, name in enumerate(AXES):
        pid, pre = _AP_PID[axis], f"ATC_RAT_{_AP_AX[axis]}"
        tar, act, err = (tk.col(pid, f) for f in ("Tar", "Act", "Err"))
        des = np.radians(tk.col("RATE", _AP_DES[axis]))
        f_t, f_e, f_d = (params.get(f"{pre}_{s}", math.nan) for s in ("FLTT", "FLTE", "FLTD"))
        tried = []
        for lag in range(3):  # the target the PID took: RATE.*Des of this tick or before
            idx, seen = tk.back(lag)
            m = tk.flying & tk.follows & seen
            u = des[idx]
            score = float(np.mean((tar[prev] + _lp_alpha(f_t, dt) * (u - tar[prev]) - tar)[m]
                                  ** 2)) if m.any() else math.inf
            tried.append((score, lag, m, u))
        _, lag, m, u = min(tried, key=lambda c: c[0])
        n = int(m.sum())
        if n < _MIN_SAMPLES:
            why = f"only {n} consecutive ticks in flight"
            checks += [_unchecked("ardupilot", el, name, _AP_SRC["pid"], f"{pre}_{s}",
                                  params.get(f"{pre}_{s}", math.nan), why)
                       for el, s in (("target low-pass", "FLTT"), ("error low-pass", "FLTE"),
                                     ("rate P", "P"), ("rate I", "I"), ("rate D", "D"))]
            continue
        lags.append(lag)
        checks.append(_first_order("target low-pass", name, f"{pre}_FLTT", u[m], tar[prev][m],
                                   tar[m], dt[m], f_t, dt_ref,
                                   f"{n} ticks; {pid}.Tar from RATE.{_AP_DES[axis]} of {lag} "
                                   f"tick(s) before, dt = ANG.Dt"))
        checks.append(_first_order("error low-pass", name, f"{pre}_FLTE", (tar - act)[m],
                                   err[prev][m], err[m], dt[m], f_e, dt_ref,
                                   f"{n} ticks; {pid}.Err from Tar - Act"))
        scaled = err * tk.col(pid, "Dmod")
        p_log, out = params.get(f"{pre}_P", math.nan), tk.col(pid, "P")[m]
        checks.append(_check("ardupilot", "rate P", name, _AP_SRC["pid"], f"{pre}_P",
                             _rel(out - p_log * scaled[m], out), _slope(scaled[m], out), p_log,
                             f"{n} ticks; P = kP Err Dmod (the slew limiter's modifier)"))
        checks.append(_ap_i(name, pre, tk.col(pid, "I"), err, tk.col(pid, "Flags"), dt, m,
                            prev, params))
        checks.append(_ap_d(name, pre, tk.col(pid, "D"), err, tk.col(pid, "Dmod"), dt, m,
                            tk.follows, f_d, params))
    return checks, (int(np.bincount(lags).argmax()) if lags else None)


def _ap_i(name: str, pre: str, integ: np.ndarray, err: np.ndarray, flags: np.ndarray,
          dt: np.ndarray, m: np.ndarray, prev: np.ndarray, params: Mapping[str, float]
          ) -> ElementCheck:
    """``I += kI Err dt`` with this tick's error, before the output; shrink-only at the
    output limit; within IMAX."""
    ki, imax = params.get(f"{pre}_I", math.nan), abs(params.get(f"{pre}_IMAX", math.inf))
    flags, before = flags.astype(int), integ[prev]
    limit = (flags & _AP_FLAG_LIMIT) > 0
    may = ~limit | ((before > 0) & (err < 0)) | ((before < 0) & (err > 0))
    use = m & ((flags & _AP_FLAG_I_SET) == 0)
    pred = np.where(may, np.clip(before + ki * err * dt, -imax, imax), before)
    free = use & may & (np.abs(integ) < 0.999 * imax)
    fit = _slope((err * dt)[free], (integ - before)[free])
    return _check("ardupilot", "rate I", name, _AP_SRC["i"], f"{pre}_I",
                  _rel((pred - integ)[use], (integ - before)[use]), fit, ki,
                  f"{int(use.sum())} ticks (none with the integrator set from outside), "
                  f"{int((use & limit).sum())} at the output limit; residual relative to "
                  f"the integral's growth", _agrees(fit, ki, _FLOOR["I"]))


def _ap_d(name: str, pre: str, d_out: np.ndarray, err: np.ndarray, dmod: np.ndarray,
          dt: np.ndarray, m: np.ndarray, follows: np.ndarray, f_d: float,
          params: Mapping[str, float]) -> ElementCheck:
    """``D = kD Dmod LP_FLTD(dErr / dt)``; the derivative filter's state is not logged, so it
    runs along each stretch of consecutive ticks, its first ticks left out."""
    kd = params.get(f"{pre}_D", math.nan)
    alpha = _lp_alpha(f_d, dt)
    raw = np.r_[0.0, np.diff(err)] / dt
    deriv, since = np.zeros(len(err)), np.zeros(len(err), int)
    for k in np.flatnonzero(follows):
        deriv[k] = deriv[k - 1] + alpha[k] * (raw[k] - deriv[k - 1])
        since[k] = since[k - 1] + 1
    use = m & (since > math.ceil(10.0 / max(float(np.median(alpha)), 1e-3)))
    x = (deriv * dmod)[use]
    fit = _slope(x, d_out[use])
    return _check("ardupilot", "rate D", name, _AP_SRC["pid"], f"{pre}_D",
                  _rel(d_out[use] - kd * x, d_out[use]), fit, kd,
                  f"{int(use.sum())} ticks; the derivative of Err through FLTD {f_d:g} Hz, "
                  f"run along each stretch of consecutive ticks", _agrees(fit, kd, _FLOOR["D"]))


def _ap_att_error(q_t: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """``thrust_heading_rotation_angles``: the tilt error (between the body's and the
    target's thrust vectors, in body axes) and the heading error left after it, rad."""
    up = np.tile([0.0, 0.0, -1.0], (len(q_t), 1))
    v_t, v_b = _rotate(q_t, up), _rotate(q_b, up)
    cross = np.cross(v_b, v_t)
    angle = np.arccos(np.clip(np.sum(v_b * v_t, 1), -1.0, 1.0))
    length = np.linalg.norm(cross, axis=1)
    axis = np.where(((length > 0) & (angle > 0))[:, None],
                    cross / np.maximum(length, 1e-300)[:, None], up)
    q_c = np.column_stack([np.cos(angle / 2),
                           _rotate(_qinv(q_b), axis) * np.sin(angle / 2)[:, None]])
    heading = _rotvec(_qmul(_qmul(_qinv(q_c), _qinv(q_b)), q_t))[:, 2]
    return np.column_stack([_rotvec(q_c)[:, :2], heading])


def _sqrt_controller(err: np.ndarray, p: float, accel: float) -> np.ndarray:
    """ArduPilot's ``sqrt_controller``: ``p err`` within ``accel / p^2``, a square root
    beyond (its last-step clamp, |rate| <= |err| / dt, binds only for p dt > 1)."""
    if accel <= 0 or p <= 0:
        return p * err
    lin = accel / p ** 2
    far = np.sqrt(np.maximum(2.0 * accel * (np.abs(err) - lin / 2.0), 0.0))
    return np.where(np.abs(err) <= lin, p * err, np.sign(err) * far)


def _ap_angle(tk: _Ticks, params: Mapping[str, float], target_lag: int | None
              ) -> list[ElementCheck]:
    """Angle P per axis (RATE.*Des from ANG), and the loop order."""
    des_att = np.radians(np.column_stack([tk.col("ANG", k) for k in ("DesRoll", "DesPitch",
                                                                     "DesYaw")]))
    att = np.radians(np.column_stack([tk.col("ANG", k) for k in ("Roll", "Pitch", "Yaw")]))
    q_t, q_b = _q_from_euler(des_att), _q_from_euler(att)
    des = np.radians(np.column_stack([tk.col("RATE", d) for d in _AP_DES]))
    accel = []
    for c, (lo, hi) in zip("RPY", _AP_ACCEL_CLAMP, strict=True):
        a = math.radians(params.get(f"ATC_ACCEL_{c}_MAX", 0.0) * 0.01) / 2.0
        accel.append(min(max(a, lo), hi) if a > 0 else 0.0)
    p_log = [params.get(f"ATC_ANG_{a}_P", math.nan) for a in _AP_AX]
    tried = []
    for lag in range(3):  # the attitude of this tick, of one before, two
        idx, seen = tk.back(lag)
        m = tk.flying & seen
        err = _ap_att_error(q_t[idx], q_b[idx])
        score = sum(float(np.mean((_sqrt_controller(err[m, i], p_log[i], accel[i]) -
                                   des[m, i]) ** 2)) for i in range(3)) if m.any() else math.inf
        tried.append((score, lag, m, err))
    _, lag, m, err = min(tried, key=lambda c: c[0])
    n = int(m.sum())
    checks = []
    for i, name in enumerate(AXES):
        if n < _MIN_SAMPLES:
            checks.append(_unchecked("ardupilot", "angle P", name, _AP_SRC["ang"],
                                     f"ATC_ANG_{_AP_AX[i]}_P", p_log[i],
                                     f"only {n} ticks in flight"))
            continue
        e, y = err[m, i], des[m, i]

        def cost(p: float, e: np.ndarray = e, y: np.ndarray = y, i: int = i) -> float:
            return float(np.mean((_sqrt_controller(e, p, accel[i]) - y) ** 2))

        lin = accel[i] / p_log[i] ** 2 if accel[i] > 0 else math.inf
        checks.append(_check(
            "ardupilot", "angle P", name, _AP_SRC["ang"], f"ATC_ANG_{_AP_AX[i]}_P",
            _rel(_sqrt_controller(e, p_log[i], accel[i]) - y, y), _minimize(cost, 0.01, 50.0),
            p_log[i], f"{n} ticks; RATE.{_AP_DES[i]} from sqrt_controller(P, error) on ANG "
            f"(target, attitude) of {lag} tick(s) before; linear within {lin:.2f} rad, "
            f"errors up to {float(np.max(np.abs(e), initial=0.0)):.2f} rad"))
    if target_lag is None or n < _MIN_SAMPLES:
        return checks + [_unchecked("ardupilot", "loop order", a, _AP_SRC["order"],
                                    "angle_delay_steps", _AP_ORDER_DOC,
                                    "needs the PID, RATE and ANG records in flight")
                         for a in AXES]
    fitted, resid = float(lag + target_lag), max(c.residual_rel for c in checks)
    note = (f"the rate target uses the attitude of {lag} tick(s) before it, the rate PID the "
            f"target of {target_lag} tick(s) before; 'logged' = ../shared/sitl/LOOPS.md's "
            f"reading (mavquad.stockloop has no ArduPilot loop)")
    return checks + [_check("ardupilot", "loop order", a, _AP_SRC["order"],
                            "angle_delay_steps", resid, fitted, _AP_ORDER_DOC, note,
                            fitted == _AP_ORDER_DOC) for a in AXES]


def _ap_gyro(data: Data, params: Mapping[str, float], missing: list[str]
             ) -> list[ElementCheck]:
    """``PIDx.Act`` from the raw gyro (``GYR`` instance 0) through the biquad at
    ``INS_GYRO_FILTER`` and the sensor rate (``IMU.GHz``), the latest sample at each tick,
    less the EKF's gyro bias (``XKF1.G*``, core 0) that the AHRS takes off."""
    from mavquad.stackloop import butterworth_biquad

    logged, src = params.get("INS_GYRO_FILTER", math.nan), _AP_SRC["gyro"]

    def unchecked(why: str) -> list[ElementCheck]:
        return [_unchecked("ardupilot", "gyro low-pass", a, src, "INS_GYRO_FILTER", logged,
                           why) for a in AXES]

    if missing:
        return unchecked(f"the log has no {', '.join(missing)} records: IMU.Gyr* is the gyro "
                         f"after INS_GYRO_FILTER (and at 25 Hz); the raw samples need "
                         f"LOG_BITMASK bit 19 (IMU_RAW)")
    gyr, imu = data["GYR"], data.get("IMU")
    sel = gyr["I"] == 0
    t_s, x = gyr["SampleUS"][sel], np.column_stack([gyr[f"Gyr{c}"][sel] for c in "XYZ"])
    if len(t_s) < _MIN_SAMPLES:
        return unchecked(f"only {len(t_s)} raw gyro samples of instance 0")
    if imu is not None and "GHz" in imu and (imu["I"] == 0).any():
        rate_hz = float(np.median(imu["GHz"][imu["I"] == 0]))
    else:
        rate_hz = 1e6 / float(np.mean(np.diff(t_s)))
    t_tick = data["PIDR"]["TimeUS"]
    act = np.column_stack([data[k]["Act"][_match(data[k]["TimeUS"], t_tick)[0]]
                           for k in _AP_PID])
    j, ok = _hold(t_s, t_tick)
    gap = np.r_[True, np.diff(t_s) > 3e6 / rate_hz]
    started = t_s[np.maximum.accumulate(np.where(gap, np.arange(len(t_s)), 0))]
    ok &= _ap_flying(data, t_tick) & (t_tick - started[j] > _AP_GYRO_SETTLE_S * 1e6)
    bias, bias_note = np.zeros_like(act), "the AHRS gyro bias fitted as a constant (no XKF1)"
    xk = data.get("XKF1")
    if xk is not None and (xk["C"] == 0).any():
        c0 = xk["C"] == 0
        jb, seen = _hold(xk["TimeUS"][c0], t_tick, max_age_us=_MAX_HOLD_US)
        bias = np.radians(np.column_stack([xk[f"G{c}"][c0] for c in "XYZ"]))[jb]
        ok &= seen
        bias_note = "less XKF1.G* (EKF core 0's gyro bias, logged to 0.01 deg/s)"
    n = int(ok.sum())
    if n < _MIN_SAMPLES:
        return unchecked(f"only {n} ticks in flight with raw gyro samples before them")
    starts = np.flatnonzero(gap)

    def predict(cutoff_hz: float) -> np.ndarray:
        (b0, b1, b2), (a1, a2) = butterworth_biquad(cutoff_hz, rate_hz)
        out = _biquad_runs(x, starts, [b0, b1, b2], [1.0, a1, a2])[j] - bias
        return out if xk is not None else out + (act - out)[ok].mean(axis=0)

    base = predict(logged)
    checks = []
    for axis, name in enumerate(AXES):
        def cost(f: float, axis: int = axis) -> float:
            return float(np.mean((predict(f)[ok, axis] - act[ok, axis]) ** 2))

        checks.append(_check(
            "ardupilot", "gyro low-pass", name, src, "INS_GYRO_FILTER",
            _rel(base[ok, axis] - act[ok, axis], act[ok, axis]),
            _minimize(cost, 1.0, 0.45 * rate_hz), logged,
            f"{n} ticks; GYR instance 0 at {rate_hz:g} Hz (IMU.GHz), the latest sample at "
            f"each tick, {bias_note}"))
    return checks


def _check_ardupilot(p: Path, override: Mapping[str, float] | None) -> list[ElementCheck]:
    data, params = _read_dataflash(p)
    params.update(override or {})
    missing = {g: [k for k in kinds if k not in data] for g, kinds in _AP_NEEDS.items()}
    if missing["pid"]:
        raise LogError(f"{p}: no loop element can be checked: the log has no "
                       f"{', '.join(missing['pid'])} records (LOG_BITMASK ATTITUDE_FAST and "
                       f"PID)")
    tk = _Ticks(data)
    checks, lag = _ap_pid(tk, params)
    return checks + _ap_angle(tk, params, lag) + _ap_gyro(data, params, missing["gyro"])


def check_loop_elements(path: str | Path, *, params: Mapping[str, float] | None = None
                        ) -> list[ElementCheck]:
    """Check, open-loop, each element of the loop that the log shows both sides of, against
    the stack's own computation with the log's parameters.

    Parameters
    ----------
    path : str or pathlib.Path
        A PX4 ULog (the high-rate topics, ``SDLOG_PROFILE`` bit 16) or an ArduPilot
        DataFlash log (``LOG_BITMASK`` ATTITUDE_FAST and PID; bit 19 for the gyro filter),
        recognised by content.
    params : mapping of str to float, optional
        Parameters that replace the log's own (the stack's names and units), e.g. to see a
        check flag a parameter other than the one that flew.

    Returns
    -------
    list of ElementCheck
        Per element and axis, from the gyro to the loop order; an element the log cannot
        show is ``"not checkable"``, its note saying why.

    Raises
    ------
    LogFormatError
        The file is unreadable, or neither a ULog nor a DataFlash log.
    LogError
        The log has none of the topics (or records) any element needs; the message names
        the missing ones.

    Examples
    --------
    >>> check_loop_elements("no-such.ulg")
    Traceback (most recent call last):
    ...
    sitl_bridge.errors.LogFormatError: no-such.ulg: cannot read: No such file or directory
    """
    p = Path(path)
    fmt = detect_format(p)
    if fmt == "ulog":
        return _check_px4(p, params)
    if fmt == "dataflash":
        return _check_ardupilot(p, params)
    raise LogFormatError(f"{p}: a {FORMAT_NAMES[fmt]} holds none of a stack's own loop "
                         f"signals; give the PX4 ULog or the ArduPilot DataFlash log")
