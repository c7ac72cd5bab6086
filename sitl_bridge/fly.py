"""The torque streamer: telemetry in, ``u = -K x`` out, with a link watchdog.

Offboard: every ATTITUDE forms the state ``[phi, p, theta, q, psi, r]`` (Euler angles and
body rates; the paper's Euler rates at hover), computes ``u = -K x`` in N, converts it to
torque (``arm_m * u``, the b = l / I convention) and to normalized torque (divided by the
airframe's maximum torque per axis, clipped to [-1, 1]), and answers with one
SET_ACTUATOR_CONTROL_TARGET. The vehicle is asked for ATTITUDE at ``rate_hz``, so the
setpoints go out at that rate (and, in lockstep, drive the simulation), and to stop the
default streams the streamer does not read (:data:`UNREAD_STREAMS`).

Hostile telemetry: an ATTITUDE with a non-finite field, or one whose time jumps more than
:data:`MAX_TIME_JUMP_MS` ahead, is counted (``bad_telemetry``) and not used; no setpoint is
computed from it. A leap is believed once a second ATTITUDE continues from it (the stream
really moved on, after an outage). At the end the vehicle's count of accepted setpoints (the
disarm ACK) gives the setpoints lost on the way, which goes into the flight record as an event.
A gap of :data:`OUTAGE_MS` or more in the telemetry is recorded as an event too.

If the recorder fails (a full disk), streaming stops at once: the vehicle's watchdog puts it
in its onboard level hold, and :class:`~sitl_bridge.errors.RecordingError` says what failed.

Onboard: the design's K is mapped to the flavor's parameters (:mod:`sitl_bridge.params.gains`),
set with PARAM_SET and each echo verified; then the vehicle flies itself.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from mavquad.design import LoadedDesign

from .errors import InputError, LinkTimeout, RecordingError, VehicleRefused
from .link.client import VehicleInfo, command, identify
from .link.lean import SetActuatorControlTarget
from .link.transport import Link, mavlink
from .params.gains import k_to_params
from .params.upload import read_param, set_param
from .record.child import RecorderClient as Recorder
from .sim import DEFAULT_INTERVALS_S, MAV_CMD_RESET_STATE

__all__ = ["FlightResult", "fly", "require_own_loop"]

Mode = Literal["offboard", "onboard"]
#: ATTITUDE older than this (wall clock) stops the streamer, s.
TELEMETRY_TIMEOUT_S = 1.0
#: A gap in ATTITUDE at least this long (vehicle time) is reported as an outage, ms.
OUTAGE_MS = 200
#: An ATTITUDE stamped this much later than the previous one is not believed, ms.
MAX_TIME_JUMP_MS = 1000
#: Known excitation of recorded offboard flights: a PRBS of this fraction of each axis's
#: maximum torque, a new random sign every EXCITATION_HOLD setpoints (#12: 0.5 % resolves
#: the retained poles to a few mrad/s; 5 % gives 1.7 rad attitude peaks on this airframe).
EXCITATION_DEFAULT = 0.005
EXCITATION_HOLD = 4
#: Further initial conditions (roll, pitch, yaw; rad) a recorded flight is reset to, at equal
#: shares of its duration: four transients instead of one resolve the retained poles of an
#: onboard flight (no excitation there) to a few mrad/s in 10 s (#12).
RESETS_DEFAULT = ((-0.3, 0.3, -0.4), (0.2, 0.3, 0.4), (-0.3, -0.3, -0.4))
#: Streams the vehicle sends by default that the streamer never reads: turned off.
UNREAD_STREAMS = tuple(n for n in DEFAULT_INTERVALS_S if n not in ("HEARTBEAT", "ATTITUDE"))


@dataclass
class FlightResult:
    """What a flight did: the received trajectory and counters.

    Attributes
    ----------
    mode, flavor : str
        "offboard" or "onboard"; "px4" or "ardupilot".
    t_s : list of float
        Vehicle time of each received ATTITUDE, s.
    x : list of tuple of float
        The state at those times: phi rad, p rad/s, theta rad, q rad/s, psi rad, r rad/s.
    setpoints_sent, telemetry_received, late_or_lost, bad_telemetry : int
        Counters of the stream.
    wall_s : float
        Wall-clock duration, s.
    stopped_by : str
        "duration", or why the flight ended early.
    """

    mode: str
    flavor: str
    t_s: list[float] = field(default_factory=list)
    x: list[tuple[float, ...]] = field(default_factory=list)
    setpoints_sent: int = 0
    telemetry_received: int = 0
    late_or_lost: int = 0
    bad_telemetry: int = 0
    #: setpoints sent again because the vehicle offered the same ATTITUDE again
    setpoints_resent: int = 0
    #: setpoints the vehicle accepted (from the disarm ACK; None if it did not say)
    setpoints_accepted: int | None = None
    wall_s: float = 0.0
    params_set: dict[str, float] = field(default_factory=dict)
    stopped_by: str = "duration"

    @property
    def duration_s(self) -> float:
        """Simulated time flown, s."""
        return self.t_s[-1] - self.t_s[0] if self.t_s else 0.0

    def final_attitude_error_rad(self) -> float:
        """Norm of (phi, theta, psi) at the end, rad (the design regulates all three to 0)."""
        if not self.x:
            return math.nan
        last = self.x[-1]
        return math.sqrt(last[0] ** 2 + last[2] ** 2 + last[4] ** 2)

    @property
    def setpoints_lost(self) -> int | None:
        """Setpoints sent but not applied by the vehicle (lost, or overtaken on the way)."""
        if self.setpoints_accepted is None:
            return None
        return max(0, self.setpoints_sent - self.setpoints_accepted)

    def summary(self) -> str:
        """One paragraph for the terminal."""
        lost = ("" if self.setpoints_lost is None or self.mode != "offboard"
                else f" ({self.setpoints_lost} lost on the way)")
        bad = f", {self.bad_telemetry} bad ATTITUDE ignored" if self.bad_telemetry else ""
        return (f"flight ({self.mode}, {self.flavor}): {self.duration_s:.2f} s simulated in "
                f"{self.wall_s:.2f} s wall, {self.setpoints_sent} setpoints sent{lost}, "
                f"{self.telemetry_received} ATTITUDE received, {self.late_or_lost} late or lost"
                f"{bad}, final attitude error {self.final_attitude_error_rad():.4f} rad "
                f"(stopped by {self.stopped_by})")


_SEVERITY = {0: "fatal", 1: "fatal", 2: "fatal", 3: "error", 4: "warning", 5: "info",
             6: "info", 7: "debug"}


def _statustext_event(recorder: Recorder, msg: Any) -> None:
    """A vehicle STATUSTEXT (arming, failsafe, refused parameters) as an /events line."""
    text = msg.text if isinstance(msg.text, str) else str(msg.text)
    recorder.event(text.rstrip("\x00"), _SEVERITY.get(int(msg.severity), "info"), "vehicle")


def _finite(att: Any) -> bool:
    """Every field finite and of a size an attitude can have (not a corrupted frame).

    ``-1e3 < v < 1e3`` is ``isfinite(v) and abs(v) < 1e3`` (NaN and inf fail it), written
    out: this runs for every ATTITUDE."""
    return (-1e3 < att.roll < 1e3 and -1e3 < att.rollspeed < 1e3 and -1e3 < att.pitch < 1e3
            and -1e3 < att.pitchspeed < 1e3 and -1e3 < att.yaw < 1e3
            and -1e3 < att.yawspeed < 1e3)


def _state_of(att: Any) -> tuple[float, ...]:
    """``[phi, p, theta, q, psi, r]``: Euler angles and body rates, as flight stacks feed back.

    At hover the body rates are the Euler angle rates of the paper's state; away from it
    the Euler rates mix the axes (at roll 0.3 rad, 30 % of the pitch rate enters psi_dot),
    which no rate loop of PX4 or ArduPilot does either.
    """
    return (att.roll, att.rollspeed, att.pitch, att.pitchspeed, att.yaw, att.yawspeed)


def _control(scaled: list[list[float]], x: tuple[float, ...], kick: list[float]
             ) -> tuple[float, float, float]:
    """Normalized torque ``clip(-scaled @ x + kick, -1, 1)`` per axis, written out in plain
    floats (the hot path: no iterator or generator per row)."""
    x0, x1, x2, x3, x4, x5 = x
    r0, r1, r2 = scaled
    u0 = -(r0[0] * x0 + r0[1] * x1 + r0[2] * x2 + r0[3] * x3 + r0[4] * x4 + r0[5] * x5)
    u1 = -(r1[0] * x0 + r1[1] * x1 + r1[2] * x2 + r1[3] * x3 + r1[4] * x4 + r1[5] * x5)
    u2 = -(r2[0] * x0 + r2[1] * x1 + r2[2] * x2 + r2[3] * x3 + r2[4] * x4 + r2[5] * x5)
    return (max(-1.0, min(1.0, u0 + kick[0])), max(-1.0, min(1.0, u1 + kick[1])),
            max(-1.0, min(1.0, u2 + kick[2])))


def _only_attitude(link: Link, info: Any) -> None:
    """Turn off the vehicle's default streams the streamer does not read (MAVLink
    SET_MESSAGE_INTERVAL with -1): a lockstep period then carries one ATTITUDE and nothing
    else. Best effort: a vehicle that refuses keeps sending them, and they are ignored."""
    for name in UNREAD_STREAMS:
        try:
            command(link, info, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    [getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), -1.0])
        except VehicleRefused:
            pass


def require_own_loop(design: LoadedDesign) -> None:
    """Refuse a design made for a stack's loop (``mavquad design --stack px4``): the
    simulated vehicle flies the design's own plant (K, the lag, the hold), not that stack's
    filters and step, so neither its flight nor its check would judge that design.

    Raises
    ------
    InputError
        The design has a stack loop (the message says where to fly it instead).
    """
    if design.stack_loop is None:
        return
    st = design.stack_loop.stack
    raise InputError(f"this design was made for the {design.stack_loop.describe()}; the "
                     "simulated vehicle flies the lumped plant without those filters, so a "
                     f"flight there would not judge it: fly it on {st} (`sitl-bridge "
                     f"autopilot --stack {st} --design ...`), or make a design without "
                     "--stack for the simulated vehicle")


def fly(design: LoadedDesign, link: Link, *, mode: Mode = "offboard", duration_s: float = 10.0,
        init: tuple[float, float, float] = (0.3, -0.2, 0.1), rate_hz: float = 250.0,
        heartbeat_timeout_s: float = 5.0, progress: Callable[[str], None] | None = None,
        recorder: Recorder | None = None, upload_params: bool = True,
        telemetry_timeout_s: float = TELEMETRY_TIMEOUT_S, excitation: float | None = None,
        excitation_seed: int = 0,
        resets: tuple[tuple[float, float, float], ...] | None = None) -> FlightResult:
    """Fly one flight against the vehicle on ``link``.

    ``excitation`` (offboard): a PRBS of this fraction of the maximum torque per axis added
    to each setpoint and recorded on ``/excitation``; default :data:`EXCITATION_DEFAULT`
    when recording (a flight meant for the pole check), else none. ``resets``: further
    initial conditions the flight is reset to at equal shares of ``duration_s``; default
    :data:`RESETS_DEFAULT` when recording, else none.

    Raises
    ------
    RecordingError
        The recorder failed; streaming stopped (the vehicle fails safe to its level hold).
    LinkTimeout
        No heartbeat, an unanswered command, or telemetry that goes stale mid-flight.
    VehicleRefused
        A command or a parameter was refused.
    """
    require_own_loop(design)
    def say(msg: str, level: str = "info", name: str = "sitl-bridge") -> None:
        if progress is not None:
            progress(msg)
        if recorder is not None:
            recorder.event(msg, level, name)

    if recorder is not None:
        link.taps.append(recorder.mavlink)

        def statustext(msg: Any, direction: str) -> None:
            if direction == "rx" and msg.get_type() == "STATUSTEXT":
                _statustext_event(recorder, msg)

        link.taps.append(statustext)
    try:
        exc = (EXCITATION_DEFAULT if recorder is not None else 0.0) if excitation is None \
            else excitation
        more = (RESETS_DEFAULT if recorder is not None else ()) if resets is None else resets
        return _fly(design, link, mode, duration_s, init, rate_hz, heartbeat_timeout_s, say,
                    recorder, upload_params, telemetry_timeout_s, exc, excitation_seed, more)
    except RecordingError:
        link.taps.clear()  # stop feeding the dead recorder; send nothing more
        if progress is not None:
            progress("recording failed: stopped streaming; the vehicle's watchdog puts it in "
                     "its onboard level hold")
        raise


def _prepare(design: LoadedDesign, link: Link, mode: Mode, init: tuple[float, float, float],
             rate_hz: float, heartbeat_timeout_s: float, say: Callable[..., None],
             recorder: Recorder | None, upload_params: bool
             ) -> tuple[VehicleInfo, FlightResult, list[list[float]], Any, int]:
    """Before the flight: find the vehicle, set its gains (onboard), ask for ATTITUDE alone at
    ``rate_hz``, arm, reset to ``init``. Returns the vehicle, the result to fill, the
    normalized gains, the torque limits and the vehicle time of the reset, ms."""
    info = identify(link, heartbeat_timeout_s)
    res = FlightResult(mode, info.flavor)
    say(f"vehicle found: {info.flavor}, sysid {info.sysid}")
    k = design.k
    arm = design.airframe.arm_m
    tmax = design.airframe.max_torque_nm
    # normalized torque per unit state: arm * K[i] / tmax[i] (plain floats: the hot path)
    scaled = [[float(arm * k[i, j] / tmax[i]) for j in range(6)] for i in range(3)]
    if mode == "onboard" and upload_params:
        for name, value in k_to_params(k, design.airframe, info.flavor).items():
            _value, ptype = read_param(link, info, name)
            res.params_set[name] = set_param(link, info, name, value, ptype)
            say(f"parameter {name} = {res.params_set[name]:.9g}", name="param")
        say(f"{len(res.params_set)} parameters set and verified")
    interval_us = 1e6 / rate_hz
    command(link, info, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            [mavlink.MAVLINK_MSG_ID_ATTITUDE, interval_us])
    _only_attitude(link, info)
    command(link, info, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0])
    ack = command(link, info, MAV_CMD_RESET_STATE, [init[0], init[1], init[2], 0.0, 0.0, 0.0])
    t0_ms = int(getattr(ack, "result_param2", 0) or 0)
    if recorder is not None:
        recorder.event(f"reset to roll {init[0]}, pitch {init[1]}, yaw {init[2]} rad",
                       "info", "reset", t0_ms / 1000.0)
    say(f"armed; reset to roll {init[0]}, pitch {init[1]}, yaw {init[2]} rad at t = {t0_ms} ms")
    return info, res, scaled, tmax, t0_ms


def _finish(link: Link, info: VehicleInfo, res: FlightResult, mode: Mode,
            say: Callable[..., None]) -> None:
    """After the flight: disarm (its ack counts the setpoints the vehicle applied), and say
    what was lost on the way."""
    try:
        ack = command(link, info, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0], timeout_s=0.25,
                      retries=8)
        res.setpoints_accepted = int(getattr(ack, "result_param2", 0) or 0)
    except (LinkTimeout, VehicleRefused):
        say("disarm was not acknowledged: the vehicle may still be armed", "warning")
    if mode == "offboard" and res.setpoints_lost is not None:
        share = 100.0 * res.setpoints_lost / max(1, res.setpoints_sent)
        say(f"setpoints: {res.setpoints_sent} sent, {res.setpoints_accepted} applied by the "
            f"vehicle, {res.setpoints_lost} lost or overtaken on the way ({share:.1f} %)",
            "warning" if res.setpoints_lost else "info", "link")
    if res.bad_telemetry:
        say(f"{res.bad_telemetry} ATTITUDE messages ignored (not finite, or time leaps ahead)",
            "warning", "link")


def _fly(design: LoadedDesign, link: Link, mode: Mode, duration_s: float,
         init: tuple[float, float, float], rate_hz: float, heartbeat_timeout_s: float,
         say: Callable[..., None], recorder: Recorder | None, upload_params: bool,
         telemetry_timeout_s: float, excitation: float = 0.0, excitation_seed: int = 0,
         resets: tuple[tuple[float, float, float], ...] = ()) -> FlightResult:
    info, res, scaled, tmax, t0_ms = _prepare(design, link, mode, init, rate_hz,
                                              heartbeat_timeout_s, say, recorder, upload_params)
    wall0 = time.monotonic()
    last_rx = wall0
    last_ms: int | None = None
    leap_ms: int | None = None  # a time leap not yet confirmed by the next ATTITUDE
    last_setpoint: Any = None  # the last SET_ACTUATOR_CONTROL_TARGET, to answer a repeat
    expected_ms = 1000.0 / rate_hz
    prbs = random.Random(excitation_seed)
    kick = [0.0, 0.0, 0.0]
    pending = list(resets)
    share_s = duration_s / (1 + len(pending))
    try:
        while True:
            msgs = link.recv(0.05, max_datagrams=1)  # one datagram per turn (lockstep)
            now = time.monotonic()
            atts = [m for m, _ in msgs if m.get_type() == "ATTITUDE"
                    and m.time_boot_ms >= t0_ms and m.get_srcSystem() == info.sysid]
            for att in atts:
                if att.time_boot_ms == last_ms and last_setpoint is not None:
                    # the vehicle offers the same sample again (lockstep, our answer was
                    # lost): answer again, with the same stamp, so it is applied at most once
                    link.send(last_setpoint)
                    res.setpoints_resent += 1
                    last_rx = now
                    continue
                if last_ms is not None and att.time_boot_ms <= last_ms:
                    continue  # duplicate or out of order
                if not _finite(att):
                    res.bad_telemetry += 1
                    continue
                if last_ms is not None and att.time_boot_ms - last_ms > MAX_TIME_JUMP_MS:
                    if leap_ms is None or not 0 < att.time_boot_ms - leap_ms <= 10 * expected_ms:
                        leap_ms = att.time_boot_ms
                        res.bad_telemetry += 1
                        continue
                leap_ms = None
                last_rx = now
                if last_ms is not None and att.time_boot_ms - last_ms > 1.5 * expected_ms:
                    res.late_or_lost += int(round((att.time_boot_ms - last_ms) / expected_ms)) - 1
                    if att.time_boot_ms - last_ms >= OUTAGE_MS:
                        say(f"telemetry gap: no ATTITUDE for {att.time_boot_ms - last_ms} ms of "
                            "vehicle time (an outage; the vehicle fails safe past its watchdog)",
                            "warning", "link")
                if pending and att.time_boot_ms - t0_ms >= 1000.0 * share_s * (
                        1 + len(resets) - len(pending)):
                    # reset instead of answering this sample, so that no setpoint is in
                    # flight (in lockstep an extra one would delay the loop by a period)
                    ic = pending.pop(0)
                    ack = command(link, info, MAV_CMD_RESET_STATE, [*ic, 0.0, 0.0, 0.0])
                    t_ms = int(getattr(ack, "result_param2", 0) or 0)
                    if recorder is not None:
                        recorder.event(f"reset to roll {ic[0]}, pitch {ic[1]}, yaw {ic[2]} "
                                       "rad", "info", "reset", t_ms / 1000.0)
                    last_ms = last_setpoint = None  # a new transient starts here
                    last_rx = time.monotonic()
                    break
                last_ms = att.time_boot_ms
                res.telemetry_received += 1
                x = _state_of(att)
                res.t_s.append((att.time_boot_ms - t0_ms) / 1000.0)
                res.x.append(x)
                t_v = att.time_boot_ms / 1000.0
                if recorder is not None and mode != "offboard":
                    recorder.state(t_v, x)
                if mode == "offboard":
                    if excitation and res.setpoints_sent % EXCITATION_HOLD == 0:
                        kick = [excitation * prbs.choice((-1.0, 1.0)) for _ in range(3)]
                    c0, c1, c2 = _control(scaled, x, kick)
                    last_setpoint = SetActuatorControlTarget(
                        int(time.monotonic() * 1e6), 0, info.sysid, info.compid,
                        [c0, c1, c2, 0.0, 0.0, 0.0, 0.0, 0.0])
                    link.send(last_setpoint)
                    res.setpoints_sent += 1
                    if recorder is not None:  # the state, the setpoint, the excitation
                        torque_nm = (c0 * tmax[0], c1 * tmax[1], c2 * tmax[2])
                        if excitation:
                            k0, k1, k2 = kick
                            recorder.control(t_v, x, torque_nm, (c0, c1, c2),
                                             (k0 * tmax[0], k1 * tmax[1], k2 * tmax[2]),
                                             (k0, k1, k2))
                        else:
                            recorder.control(t_v, x, torque_nm, (c0, c1, c2))
                elif link.endpoint.kind != "tcp":
                    link.send(link.mav.system_time_encode(int(time.time() * 1e6), att.time_boot_ms))
            # after the batch: time this process spent blocked (a full recorder pipe) with an
            # answer already waiting is not staleness
            if now - last_rx > telemetry_timeout_s:  # none arrived, or none believable
                res.stopped_by = "telemetry watchdog"
                say(f"telemetry watchdog: ATTITUDE stale for {now - last_rx:.1f} s, "
                    "stopped streaming", "error", "watchdog")
                raise LinkTimeout(f"ATTITUDE stale for {now - last_rx:.1f} s: stopped "
                                  "streaming")
            if res.t_s and res.t_s[-1] >= duration_s:
                break

    finally:
        res.wall_s = time.monotonic() - wall0
    _finish(link, info, res, mode, say)
    return res
