"""ArduPilot's loop elements checked against its DataFlash log (the package docstring says
which)."""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ...errors import LogError, LogFormatError
from .common import (
    _AP_GYRO_SETTLE_S,
    _AP_SRC,
    _FLOOR,
    _MAX_HOLD_US,
    _MIN_SAMPLES,
    AXES,
    FIT_TOLERANCE,
    Data,
    ElementCheck,
    _agrees,
    _alpha_to_hz,
    _biquad_runs,
    _check,
    _hold,
    _lp_alpha,
    _match,
    _minimize,
    _q_from_euler,
    _qinv,
    _qmul,
    _rel,
    _rotate,
    _rotvec,
    _slope,
    _unchecked,
)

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
