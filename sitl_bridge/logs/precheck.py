"""Can this log decide a pole check? Asked before any identification of a real-stack log.

Each reason says what is missing and what would decide it. The rules, with their numbers:

* the vehicle was armed and airborne (a land detector, or armed when the log has none);
* flown time of at least ``MIN_FLOWN_S`` and of ``TIME_CONSTANTS`` time constants of the
  slowest pole to check (``TIME_CONSTANTS / min |Re p|``);
* the state (angles and body rates, at the rate of the slower of the two) sampled at
  least ``SAMPLES_PER_RAD`` x the fastest pole's modulus, in Hz per rad/s: the fastest
  pole's time constant must span at least 5 samples, ``dt |p| <= 0.2``;
* a known input (the controller output logged) or a free response (reset events);
* excitation: the body rates move by at least ``MIN_RATE_SPAN_RAD_S`` peak to peak while
  flying (a vehicle sitting still identifies nothing);
* what the identification models: with the attitude setpoint logged and a design to
  check, the setpoint is the known input of the stack's cascade (:mod:`.setpointcheck`) and
  its moves are the excitation; otherwise :func:`sitl_bridge.check.poles.check_flight` fits free
  responses, so a log without resets must show the attitude setpoint held (within
  ``MAX_SETPOINT_SPAN_RAD`` peak to peak on every axis) while flying; a setpoint that moves,
  or is not logged, makes the motion a forced response the fit would misread.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .convert import LogFacts
from .source import flown_intervals

__all__ = ["Precheck", "precheck", "flown_intervals", "MIN_FLOWN_S", "TIME_CONSTANTS",
           "SAMPLES_PER_RAD", "MIN_RATE_SPAN_RAD_S", "MAX_SETPOINT_SPAN_RAD", "FLYING_KINDS"]

MIN_FLOWN_S = 5.0
TIME_CONSTANTS = 5.0
SAMPLES_PER_RAD = 5.0
MIN_RATE_SPAN_RAD_S = 0.02
MAX_SETPOINT_SPAN_RAD = 0.01
#: Vehicle kinds the attitude model of the design describes.
FLYING_KINDS = ("multirotor",)


@dataclass
class Precheck:
    """The answer: ``decidable`` with the facts found, or the reasons it is not."""

    decidable: bool
    reasons: list[str] = field(default_factory=list)
    facts: list[str] = field(default_factory=list)
    flown_s: list[tuple[float, float]] = field(default_factory=list)
    state_rate_hz: float = 0.0
    needed_rate_hz: float = 0.0


def _state_rate(t_s: np.ndarray) -> float:
    dt = np.diff(t_s)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if dt.size else 0.0


def precheck(facts: LogFacts, t_state_s: np.ndarray, states: np.ndarray,
             poles_rad_s: np.ndarray, *, resets: int = 0, poles_from: str = "",
             setpoint_input: bool = False) -> Precheck:
    """Decide whether the log can support identifying ``poles_rad_s``.

    Parameters
    ----------
    facts : LogFacts
        What the reader found (armed, airborne, rates, input).
    t_state_s, states : numpy.ndarray
        The ``/state`` samples, s and ``[phi, p, theta, q, psi, r]`` (rad, rad/s).
    poles_rad_s : numpy.ndarray
        The closed-loop poles to be checked (rad/s), complex.
    resets : int
        Free-response starts (reset events) in the log.
    poles_from : str
        Where the poles come from, for the messages (e.g. "the design").
    setpoint_input : bool
        The identification takes the logged attitude setpoint as its known input (the
        cascade fit, :mod:`.setpointcheck`): a moving setpoint is then the excitation, not a
        reason, and no controller output or reset is needed.
    """
    pc = Precheck(True)
    reasons = pc.reasons
    poles = np.asarray(poles_rad_s, dtype=complex)
    pc.facts.append(f"format {facts.fmt}; vehicle {facts.vehicle} ({facts.vehicle_source})")
    if facts.vehicle == "unknown":
        reasons.append("the vehicle type is not in the log (" + facts.vehicle_source + "): "
                       "a log that records it (HEARTBEAT, vehicle_status, VER) would decide")
    if t_state_s.size < 2:
        reasons.append("no attitude with body rates in the log: a log with the attitude "
                       "(PX4 vehicle_attitude, ArduPilot ATT, MAVLink ATTITUDE) and the body "
                       "rates would decide")
    flown = flown_intervals(facts.armed_s, facts.airborne_s)
    pc.flown_s = flown
    armed_total = sum(b - a for a, b in facts.armed_s)
    flown_total = sum(b - a for a, b in flown)
    if not facts.armed_s:
        reasons.append("the vehicle was never armed in this log: nothing flew; a log of a "
                       "flight would decide")
    elif not flown:
        reasons.append(f"armed for {armed_total:.1f} s but never airborne "
                       f"({facts.airborne_source}): a log of a flight would decide")
    pc.facts.append(f"armed {armed_total:.1f} s, flown {flown_total:.1f} s in {len(flown)} "
                    f"segment(s) (airborne from {facts.airborne_source or 'nothing'})")
    if poles.size:
        slowest = float(np.min(np.abs(poles.real)))
        fastest = float(np.max(np.abs(poles)))
        need_s = max(MIN_FLOWN_S, TIME_CONSTANTS / slowest if slowest > 0 else np.inf)
        if flown and flown_total < need_s:
            reasons.append(f"flown for {flown_total:.1f} s, shorter than the {need_s:.1f} s "
                           f"needed ({TIME_CONSTANTS:g} time constants of the slowest pole, "
                           f"|Re p| = {slowest:.3g} rad/s, and at least {MIN_FLOWN_S:g} s): "
                           "a longer flight would decide")
        in_flight = np.zeros(t_state_s.size, dtype=bool)
        for a, b in flown:
            in_flight |= (t_state_s >= a) & (t_state_s <= b)
        rate = _state_rate(t_state_s[in_flight] if in_flight.sum() > 2 else t_state_s)
        pc.state_rate_hz = rate
        pc.needed_rate_hz = SAMPLES_PER_RAD * fastest
        sources = ", ".join(f"{k} {v:.1f} Hz" for k, v in facts.rates_hz.items())
        pc.facts.append(f"state sampled at {rate:.1f} Hz ({sources}); fastest pole to check "
                        f"|p| = {fastest:.3g} rad/s needs >= {pc.needed_rate_hz:.1f} Hz")
        if t_state_s.size >= 2 and rate < pc.needed_rate_hz:
            origin = f", from {poles_from}" if poles_from else ""
            reasons.append(f"logged too slowly: the state is sampled at {rate:.1f} Hz "
                           f"({sources}), the fastest pole to check (|p| = "
                           f"{fastest:.3g} rad/s{origin}) needs >= {pc.needed_rate_hz:.1f} Hz "
                           f"({SAMPLES_PER_RAD:g} samples per rad/s): logging attitude and "
                           "rates at that rate (PX4 SDLOG_PROFILE high rate, ArduPilot "
                           "LOG_BITMASK fast attitude) would decide")
        if in_flight.sum() > 2:
            rates = states[in_flight][:, [1, 3, 5]]
            span = float(np.max(np.ptp(rates, axis=0)))
            pc.facts.append(f"body rates span {span:.3g} rad/s peak to peak in flight")
            if span < MIN_RATE_SPAN_RAD_S:
                reasons.append(f"not excited: the body rates span only {span:.3g} rad/s in "
                               f"flight (< {MIN_RATE_SPAN_RAD_S:g}): a flight with "
                               "manoeuvres or a known excitation would decide")
    pc.facts.append("input: " + (facts.torque_source or "no controller output logged") +
                    (f"; {resets} reset(s)" if resets else ""))
    if not facts.input_known and resets == 0 and not setpoint_input:
        reasons.append("neither the controller output (torque setpoint, rate controller "
                       "output) nor a free response (reset events) is in the log: a log with "
                       "either would decide")
    if setpoint_input and flown:
        pc.facts.append(f"input: the attitude setpoint ({facts.setpoint_source}), spanning "
                        f"{facts.setpoint_span_rad or 0.0:.3g} rad in flight")
    elif resets == 0 and flown:
        sp_span = facts.setpoint_span_rad
        if sp_span is None:
            reasons.append("no attitude setpoint logged while flying and no reset events: "
                           "the identification fits free responses and cannot tell a held "
                           "setpoint from a moving one; a log with the attitude setpoint "
                           "(PX4 vehicle_attitude_setpoint, ArduPilot ATT/ANG Des*) would "
                           "decide")
        else:
            axis = f", {facts.setpoint_axis}" if facts.setpoint_axis else ""
            pc.facts.append(f"attitude setpoint spans {sp_span:.3g} rad in flight "
                            f"({facts.setpoint_source}{axis})")
            if sp_span > MAX_SETPOINT_SPAN_RAD:
                reasons.append(f"the attitude setpoint moves by {sp_span:.3g} rad in flight{axis} "
                               f"(> {MAX_SETPOINT_SPAN_RAD:g}), and the fit of free responses "
                               "cannot use a moving setpoint; the cascade fit takes it as its "
                               "input when given the design (--design) and the log holds the "
                               "stack's attitude parameters (MC_* / ATC_*); a flight that holds "
                               "the setpoint (hover, position hold without wind) would decide "
                               "too")
    pc.decidable = not reasons
    return pc
