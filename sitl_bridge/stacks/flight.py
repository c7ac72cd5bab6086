"""The check manoeuvre flown through a real stack's own interfaces, over MAVLink.

Arm, take off, stream SET_ATTITUDE_TARGET at 50 Hz (attitude quaternion plus thrust, body
rates ignored), switch to offboard (PX4) or stay in guided (ArduPilot), then per axis an
attitude doublet: hold, +A, -A, back to level. ATTITUDE is asked for at 200 Hz. Every
message both ways goes to the MCAP record; the state (Euler angles and their rates) to
``/state``. Setpoints are stamped with the vehicle time of the newest ATTITUDE when sent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LinkTimeout, VehicleRefused
from ..link.client import VehicleInfo, command
from ..link.transport import Link, mavlink
from ..params.upload import read_param, set_param
from ..record.writer import Recorder
from ..sim.physics import euler_rates, quaternion_of
from .launch import StackError

__all__ = ["Doublet", "FlightData", "DEFAULT_DOUBLETS", "set_params", "fly_check",
           "PX4_OFFBOARD", "ARDUPILOT_GUIDED", "STACK_DOUBLETS", "save_flight_data",
           "load_flight_data"]

#: MAV_CMD_DO_SET_MODE custom modes: PX4 main mode 6 (offboard), ArduCopter mode 4 (guided).
PX4_OFFBOARD = 6
ARDUPILOT_GUIDED = 4
SETPOINT_HZ = 50.0
ATTITUDE_HZ = 200.0
TAKEOFF_ALT_M = 2.5
_TYPE_MASK_IGNORE_RATES = 0b00000111


@dataclass(frozen=True)
class Doublet:
    """An attitude doublet on one axis: hold, +amplitude, -amplitude, level again (s, rad)."""

    axis: int  # 0 roll, 1 pitch, 2 yaw
    amplitude_rad: float
    hold_s: float = 2.0
    step_s: float = 2.5
    #: doublets flown back to back (one window: more data, a tighter fit)
    repeats: int = 4


#: +-0.3 rad on every axis, four doublets back to back: twice the prototypes' amplitudes
#: (0.15 / 0.2 rad), still linear on both stacks (rate targets below the rate limits, angle
#: errors inside ArduPilot's linear sqrt-controller region), and the fit's sigma shrinks with
#: the amplitude.
DEFAULT_DOUBLETS = (Doublet(0, 0.3), Doublet(1, 0.3), Doublet(2, 0.3))
#: Per stack: pitch retains the design's -3 rad/s, the hardest pole to place within the
#: radius, so it gets +-0.4 rad and six doublets (ten on ArduPilot, where its identified pole
#: sits 0.05 from the prediction: with six, 3 sigma + error came out 0.091 and 0.102).
#: ArduPilot's yaw at +-0.3 rad fitted with gains 6-8 % low (its heading error goes through
#: a sqrt controller), so its yaw doublets are +-0.2 rad, six of them.
STACK_DOUBLETS = {"px4": (Doublet(0, 0.3), Doublet(1, 0.4, repeats=6), Doublet(2, 0.3)),
                  "ardupilot": (Doublet(0, 0.3), Doublet(1, 0.4, repeats=10),
                                Doublet(2, 0.2, repeats=6))}


@dataclass
class FlightData:
    """What the identification needs, in vehicle time (s)."""

    t_s: list[float] = field(default_factory=list)
    euler_rad: list[tuple[float, float, float]] = field(default_factory=list)
    #: body rates p, q, r (rad/s) of the same ATTITUDE samples
    rate_rad_s: list[tuple[float, float, float]] = field(default_factory=list)
    sp_t_s: list[float] = field(default_factory=list)
    sp_euler_rad: list[tuple[float, float, float]] = field(default_factory=list)
    #: per doublet: (axis, start s, end s) in vehicle time
    windows: list[tuple[int, float, float]] = field(default_factory=list)


def set_params(link: Link, info: VehicleInfo, values: dict[str, float],
               say: Callable[[str], None]) -> None:
    """Set each parameter with the type the vehicle reports, verified by its echo."""
    for name, value in values.items():
        try:
            _old, ptype = read_param(link, info, name)
            set_param(link, info, name, value, ptype)
        except (LinkTimeout, VehicleRefused) as exc:
            raise StackError(f"setting {name} = {value:g}: {exc}") from None
    say(f"set {len(values)} parameters: " + ", ".join(f"{k} {v:.6g}" for k, v in values.items()))


class _Pump:
    """Receives everything, records it, and keeps the newest attitude and position."""

    def __init__(self, link: Link, rec: Recorder, data: FlightData) -> None:
        self.link, self.rec, self.data = link, rec, data
        self.t_s = 0.0
        self.att: tuple[float, ...] | None = None
        self.z_m: float | None = None
        self.vz_m_s = 0.0
        self.texts: list[str] = []
        self.base_mode = 0
        self.custom_mode = 0
        self.next_heartbeat = 0.0

    def poll(self, timeout_s: float) -> None:
        if time.monotonic() >= self.next_heartbeat:  # a GCS that stays: PX4 fails safe
            self.next_heartbeat = time.monotonic() + 1.0  # (RTL) when the GCS goes quiet
            hb = self.link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.link.send(hb)
            self.rec.mavlink(hb, "tx")
        for msg, _ in self.link.recv(timeout_s):
            self.rec.mavlink(msg, "rx")
            kind = msg.get_type()
            if kind == "ATTITUDE":
                t = msg.time_boot_ms / 1000.0
                if self.data.t_s and t <= self.data.t_s[-1]:
                    continue
                self.t_s = t
                self.att = (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                            msg.yawspeed)
                self.data.t_s.append(t)
                self.data.euler_rad.append((msg.roll, msg.pitch, msg.yaw))
                self.data.rate_rad_s.append((msg.rollspeed, msg.pitchspeed, msg.yawspeed))
                dphi, dth, dpsi = euler_rates(msg.roll, msg.pitch, msg.rollspeed,
                                              msg.pitchspeed, msg.yawspeed)
                self.rec.state(t, (msg.roll, dphi, msg.pitch, dth, msg.yaw, dpsi))
            elif kind == "LOCAL_POSITION_NED":
                self.z_m, self.vz_m_s = msg.z, msg.vz
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.base_mode, self.custom_mode = msg.base_mode, msg.custom_mode
            elif kind == "STATUSTEXT":
                self.texts.append(str(msg.text))

    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str,
             stop: Callable[[], bool]) -> None:
        deadline = time.monotonic() + timeout_s
        while not pred():
            if stop():
                raise KeyboardInterrupt
            if time.monotonic() > deadline:
                said = "; ".join(self.texts[-3:]) or "no STATUSTEXT"
                raise StackError(f"{what}: not within {timeout_s:g} s (vehicle said: {said})")
            self.poll(0.05)


def _cmd(link: Link, info: VehicleInfo, pump: _Pump, cmd: int, params: list[float],
         what: str) -> None:
    try:
        command(link, info, cmd, params)
    except VehicleRefused as exc:
        said = "; ".join(pump.texts[-3:]) or "no STATUSTEXT"
        raise StackError(f"{what} refused ({exc}; vehicle said: {said})") from None
    except LinkTimeout as exc:
        raise StackError(f"{what}: {exc}") from None


def fly_check(link: Link, info: VehicleInfo, rec: Recorder, *, stack: str,
              doublets: tuple[Doublet, ...] = DEFAULT_DOUBLETS,
              stop: Callable[[], bool] = lambda: False,
              say: Callable[[str], None] = lambda _m: None) -> FlightData:
    """Take off, fly the doublets through attitude targets, disarm; returns the data."""
    data = FlightData()
    pump = _Pump(link, rec, data)
    for msg_id, hz in ((mavlink.MAVLINK_MSG_ID_ATTITUDE, ATTITUDE_HZ),
                       (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, SETPOINT_HZ)):
        _cmd(link, info, pump, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, 1e6 / hz],
             "SET_MESSAGE_INTERVAL")
    pump.wait(lambda: pump.att is not None and pump.z_m is not None, 60.0,
              "attitude and local position", stop)
    if stack == "ardupilot":
        _cmd(link, info, pump, mavlink.MAV_CMD_DO_SET_MODE, [1, ARDUPILOT_GUIDED], "GUIDED mode")
    deadline = time.monotonic() + 60.0
    while True:  # the EKF may need a while before arming is allowed
        try:
            command(link, info, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0])
            break
        except VehicleRefused:
            if time.monotonic() > deadline:
                raise StackError("arming refused for 60 s (vehicle said: "
                                 + ("; ".join(pump.texts[-3:]) or "nothing") + ")") from None
            _sleep(pump, 1.0, stop)
    say("armed")
    z0 = pump.z_m or 0.0
    # PX4 reads param7 as AMSL altitude (NaN: its MIS_TAKEOFF_ALT, 2.5 m), ArduPilot as
    # the altitude above home
    _cmd(link, info, pump, mavlink.MAV_CMD_NAV_TAKEOFF,
         [0, 0, 0, math.nan, math.nan, math.nan,
          math.nan if stack == "px4" else TAKEOFF_ALT_M], "takeoff")
    pump.wait(lambda: pump.z_m is not None and pump.z_m < z0 - 0.8 * TAKEOFF_ALT_M, 40.0,
              "reaching the takeoff altitude", stop)
    _sleep(pump, 2.0, stop)
    say(f"at {-(pump.z_m or 0):.2f} m")
    assert pump.att is not None
    yaw0 = pump.att[2]
    z_ref = pump.z_m or -TAKEOFF_ALT_M
    sp = [0.0, 0.0, 0.0]

    def thrust() -> float:
        if stack == "ardupilot":  # guided: thrust is a climb rate, 0.5 = hold
            return 0.5
        att = pump.att or (0.0, 0.0)
        tilt = max(0.5, math.cos(att[0]) * math.cos(att[1]))
        z = pump.z_m if pump.z_m is not None else z_ref
        return max(0.1, min(0.9, (0.5 + 0.12 * (z - z_ref) + 0.08 * pump.vz_m_s) / tilt))

    period = 1.0 / SETPOINT_HZ
    next_send = time.monotonic()

    def send() -> None:
        q = quaternion_of(sp[0], sp[1], yaw0 + sp[2])
        msg = link.mav.set_attitude_target_encode(int(pump.t_s * 1000) & 0xFFFFFFFF,
                                                  info.sysid, info.compid,
                                                  _TYPE_MASK_IGNORE_RATES, list(q), 0, 0, 0,
                                                  thrust())
        link.send(msg)
        rec.mavlink(msg, "tx")
        data.sp_t_s.append(pump.t_s)
        data.sp_euler_rad.append((sp[0], sp[1], sp[2]))

    def hold(duration_s: float) -> None:
        nonlocal next_send
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            if stop():
                raise KeyboardInterrupt
            if time.monotonic() >= next_send:
                send()
                next_send += period
                if next_send < time.monotonic():
                    next_send = time.monotonic() + period
            pump.poll(max(0.0, min(next_send, end) - time.monotonic()))

    hold(1.0)
    if stack == "px4":
        _cmd(link, info, pump, mavlink.MAV_CMD_DO_SET_MODE, [1, PX4_OFFBOARD], "offboard mode")
        # PX4's custom_mode holds the main mode in bits 16-23
        deadline = time.monotonic() + 10.0
        while (pump.custom_mode >> 16) & 0xFF != PX4_OFFBOARD:
            if time.monotonic() > deadline:
                raise StackError("PX4 did not report offboard mode within 10 s")
            hold(0.1)
    hold(1.0)
    for d in doublets:
        hold(d.hold_s)
        start = pump.t_s
        for value in (d.amplitude_rad, -d.amplitude_rad, 0.0) * d.repeats:
            sp[d.axis] = value
            rec.event(f"setpoint axis {d.axis} = {value:g} rad", t_vehicle_s=pump.t_s)
            hold(d.step_s)
        data.windows.append((d.axis, start, pump.t_s))
        say(f"doublet on axis {d.axis} flown ({start:.1f}-{pump.t_s:.1f} s vehicle time)")
    try:  # end the flight: disarm in the air is refused by ArduPilot without force
        command(link, info, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0])
    except (VehicleRefused, LinkTimeout) as exc:
        say(f"disarm: {exc}")
    _sleep(pump, 1.0, stop)
    return data


def _sleep(pump: _Pump, duration_s: float, stop: Callable[[], bool]) -> None:
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        if stop():
            raise KeyboardInterrupt
        pump.poll(min(0.05, max(0.0, end - time.monotonic())))



def save_flight_data(path: Path, data: FlightData) -> None:
    """Write ``data`` as ``.npz`` (so a flight can be checked again without flying it)."""
    np.savez_compressed(
        path, t_s=np.asarray(data.t_s, dtype=float),
        euler_rad=np.asarray(data.euler_rad, dtype=float).reshape(-1, 3),
        rate_rad_s=np.asarray(data.rate_rad_s, dtype=float).reshape(-1, 3),
        sp_t_s=np.asarray(data.sp_t_s, dtype=float),
        sp_euler_rad=np.asarray(data.sp_euler_rad, dtype=float).reshape(-1, 3),
        windows=np.asarray(data.windows, dtype=float).reshape(-1, 3))


def load_flight_data(path: Path) -> FlightData:
    """Read what :func:`save_flight_data` wrote."""
    with np.load(path) as z:
        return FlightData(
            t_s=[float(v) for v in z["t_s"]],
            euler_rad=[(float(a), float(b), float(c)) for a, b, c in z["euler_rad"]],
            rate_rad_s=[(float(a), float(b), float(c)) for a, b, c in z["rate_rad_s"]],
            sp_t_s=[float(v) for v in z["sp_t_s"]],
            sp_euler_rad=[(float(a), float(b), float(c)) for a, b, c in z["sp_euler_rad"]],
            windows=[(int(a), float(b), float(c)) for a, b, c in z["windows"]])
