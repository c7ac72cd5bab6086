"""PX4's loop elements checked against its ULog (the package docstring says which)."""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ...errors import LogError, LogFormatError
from .common import (
    _FLOOR,
    _MAX_HOLD_US,
    _MIN_SAMPLES,
    _PX4_SRC,
    _SETTLE,
    AXES,
    FIT_TOLERANCE,
    Data,
    ElementCheck,
    _agrees,
    _alpha_to_hz,
    _biquad_runs,
    _candidates,
    _canon,
    _check,
    _dcm_z,
    _hold,
    _lowpass_runs,
    _lp_alpha,
    _match,
    _minimize,
    _qinv,
    _qmul,
    _rel,
    _slope,
    _unchecked,
)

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
