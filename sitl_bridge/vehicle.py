"""The simulated MAVLink quadrotor: physics, onboard cascade, offboard torque, telemetry,
parameter server, commands, failsafe and lockstep.

Identity sysid 1, compid 1 (autopilot). Control modes:

* **onboard** (default): the PX4-style cascade of :mod:`sitl_bridge.onboard`, driven by the
  served parameters, holds level attitude: roll = pitch = 0 and yaw = the yaw at arming,
  0 after a reset (the paper's zero reference), the current yaw on entering failsafe;
* **offboard torque**: ``SET_ACTUATOR_CONTROL_TARGET`` group 0, ``controls[0..2]`` =
  normalized roll, pitch, yaw torque in [-1, 1]. If no setpoint arrives for ``SIM_WDOG_S``
  (default 0.2 s) the vehicle fails safe to the onboard loop holding level, says so with
  STATUSTEXT, and returns to offboard when setpoints come back.

Resetting to an initial condition: ``COMMAND_LONG`` with ``MAV_CMD_USER_1`` (31010),
params 1-3 = roll, pitch, yaw (rad), params 4-6 = body rates p, q, r (rad/s). The
``COMMAND_ACK`` carries the vehicle time of the reset (ms) in ``result_param2``.

Lockstep: physics advances one control period (1 / ``SIM_CTRL_HZ``) per received
``SET_ACTUATOR_CONTROL_TARGET`` (offboard) or ``SYSTEM_TIME`` (a tick from an onboard-mode
peer); telemetry that falls due in simulated time is sent after each advance, so a peer that
answers every ATTITUDE drives the simulation as fast as the two processes exchange packets.
The watchdog counts simulated time, so it cannot trip in lockstep. With
``lockstep_timeout_s`` set, a lockstep vehicle that hears no tick for that long (wall time)
while flying offboard advances one control period holding the last setpoint: what a lost
setpoint or a lost ATTITUDE does to a real loop, in simulated time (and the watchdog can
then trip). Without it, a lost packet stalls a lockstep flight.

Hostile input: frames that fail to parse are counted (``SYS_STATUS.errors_count1``); refused
setpoints (NaN, infinite, outside [-1, 1]) are never applied (``errors_count2``); frames refused
by signing are counted by cause (``errors_count3`` = all of them); a message whose handling
raised is counted (``errors_count4``) instead of stopping the vehicle. Duplicated setpoints
(same ``time_usec``) and ones older than the newest by less than 1 s (reordered) are not
applied. Disarming answers with the number of setpoints applied since arming in the ACK's
``result_param2``, and a STATUSTEXT gives that and the stale ones (duplicates, reordered), so
a flight log records how many were lost on the way.
"""

from __future__ import annotations

import math
import select
import struct
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavquad.airframe import Airframe

from .gcs_protocol import data_stream_intervals, ftp_nak, ping_reply, timesync_reply
from .link import Address, Link, mavlink
from .onboard import Cascade, gains_from_params
from .params import INT32, Flavor, store_for
from .physics import BodyParams, State, euler_of, initial_state, make_stepper

__all__ = ["VehicleConfig", "Vehicle", "MAV_CMD_RESET_STATE", "DEFAULT_INTERVALS_S"]

MAV_CMD_RESET_STATE = 31010  # MAV_CMD_USER_1
_AUTOPILOT = {"px4": mavlink.MAV_AUTOPILOT_PX4, "ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}
#: Telemetry and its default intervals, s.
DEFAULT_INTERVALS_S = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0, "ATTITUDE": 1 / 250,
    "ATTITUDE_QUATERNION": 1 / 250, "HIGHRES_IMU": 1 / 50, "ACTUATOR_CONTROL_TARGET": 1 / 50,
}
_ID_OF = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in DEFAULT_INTERVALS_S}
_NAME_OF = {v: k for k, v in _ID_OF.items()}
_PARAM_PACE = 4  # PARAM_VALUE messages sent per loop turn while a list is streaming
_PARAM_LISTS_QUEUED = 8  # at most this many parameter lists wait to be sent (a flood is cut)
#: A reset may ask for at most this body rate, rad/s.
_MAX_RESET_RATE_RAD_S = 50.0
_NOISE_BLOCK = 4096
_G = 9.80665


@dataclass(frozen=True)
class VehicleConfig:
    """How to run the vehicle."""

    airframe: Airframe
    flavor: Flavor = "px4"
    physics_hz: int = 1000
    lockstep: bool = False
    seed: int = 0
    noise: bool = True
    #: lockstep: advance one period holding the setpoint after this much silence (0 = wait)
    lockstep_timeout_s: float = 0.0
    #: refuse out-of-range and non-finite PARAM_SET values; by default the vehicle accepts
    #: what the flavor's real stack accepts (``sitl_bridge.params.store_for``)
    strict_params: bool = False


@dataclass
class Stats:
    """Counters for the summary line."""

    setpoints: int = 0
    bad_setpoints: int = 0
    commands: int = 0
    params_set: int = 0
    params_refused: int = 0
    failsafes: int = 0
    steps: int = 0
    #: setpoints not applied because they repeat (duplicate) or trail (reordered) the newest
    stale_setpoints: int = 0
    #: received messages whose handling raised (a bug, counted instead of crashing)
    handler_errors: int = 0
    #: setpoints accepted, and stale ones not applied, since the last arming
    setpoints_armed: int = 0
    stale_armed: int = 0
    #: lockstep periods advanced without a tick (lockstep_timeout_s)
    held_periods: int = 0
    #: the last 100,000 setpoint-to-apply latencies (real time), us
    latency_us: deque[float] = field(default_factory=lambda: deque(maxlen=100_000))


class Vehicle:
    """The simulated vehicle on one link. Drive it with :meth:`run` (or ``poll``/``advance``)."""

    def __init__(self, cfg: VehicleConfig, links: Link | Sequence[Link],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.links = [links] if isinstance(links, Link) else list(links)
        self.link = self.links[0]
        self.clock = clock
        self.params = store_for(cfg.flavor, cfg.strict_params)
        self.bp = BodyParams.of(cfg.airframe)
        self.stepper = make_stepper(self.bp)
        self.state: State = initial_state()
        self.t_s = 0.0
        self.armed = False
        self.offboard_cmd = (0.0, 0.0, 0.0)
        self.last_setpoint_s: float | None = None
        self._last_setpoint_us = 0
        self.failsafe = False
        self.yaw_hold = 0.0
        self.cascade = Cascade()
        self.torque_cmd_nm = (0.0, 0.0, 0.0)
        # telemetry rates are per link, as on PX4 (each link keeps its own streams)
        self.intervals = [dict(DEFAULT_INTERVALS_S) for _ in self.links]
        self.next_due = [dict.fromkeys(DEFAULT_INTERVALS_S, 0.0) for _ in self.links]
        self.param_queue: deque[tuple[int, Link, Address | None]] = deque()
        self.stats = Stats()
        self._rng = np.random.default_rng(cfg.seed)
        self._noise: list[float] = []
        self._t_ctrl = 0.0
        self._boot_wall = clock()
        self._requester = (0, 0)
        self.running = True

    # -- helpers ----------------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        """1 / SIM_CTRL_HZ."""
        return 1.0 / self.params["SIM_CTRL_HZ"]

    def _ms(self) -> int:
        return int(round(self.t_s * 1000.0))

    def _gauss(self) -> float:
        if not self._noise:
            self._noise = self._rng.standard_normal(_NOISE_BLOCK).tolist()
        return self._noise.pop()

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Announce ``text`` (<= 50 chars) to every peer on every link."""
        msg = self.link.mav.statustext_encode(severity, text[:50].encode())
        for link in self.links:
            link.send(msg)

    @property
    def bad_frames(self) -> int:
        """Frames that failed to parse, over all links."""
        return sum(link.bad_frames for link in self.links)

    @property
    def signing_refused(self) -> int:
        """Frames refused by signing (unsigned, bad signature, replayed), over all links."""
        return sum(link.signing_stats.refused for link in self.links)

    # -- control ----------------------------------------------------------------------
    def _control(self) -> None:
        """Choose the torque command for the next control period."""
        tmax = self.bp.tmax
        if not self.armed:
            self.torque_cmd_nm = (0.0, 0.0, 0.0)
            return
        fresh = (self.last_setpoint_s is not None
                 and self.t_s - self.last_setpoint_s <= self.params["SIM_WDOG_S"])
        if fresh:
            if self.failsafe:
                self.failsafe = False
                self.statustext("offboard setpoints back: offboard torque control")
            c = self.offboard_cmd
            self.torque_cmd_nm = (c[0] * tmax[0], c[1] * tmax[1], c[2] * tmax[2])
            return
        if self.last_setpoint_s is not None and not self.failsafe:
            self.failsafe = True
            self.stats.failsafes += 1
            self.cascade.reset()
            self.yaw_hold = euler_of(*self.state[:4])[2]
            self.statustext(f"failsafe: no setpoint for {self.params['SIM_WDOG_S']:g}s, "
                            "holding level", mavlink.MAV_SEVERITY_WARNING)
        roll, pitch, yaw = euler_of(*self.state[:4])
        yaw_err = math.remainder(self.yaw_hold - yaw, 2 * math.pi)
        g = gains_from_params(self.params, self.cfg.flavor)
        n = self.cascade.update(g, (-roll, -pitch, yaw_err), self.state[4:7],
                                self.control_period_s)
        self.torque_cmd_nm = (n[0] * tmax[0], n[1] * tmax[1], n[2] * tmax[2])

    def advance(self, duration_s: float) -> None:
        """Run physics (and the control loop at its period) for ``duration_s`` seconds."""
        dt = 1.0 / self.cfg.physics_hz
        n = max(1, round(duration_s / dt))
        for _ in range(n):
            if self.t_s >= self._t_ctrl - 1e-12:
                self._control()
                self._t_ctrl = self.t_s + self.control_period_s
            self.state = self.stepper(self.state, self.torque_cmd_nm, dt)
            self.t_s += dt
            self.stats.steps += 1

    # -- telemetry --------------------------------------------------------------------
    def emit_due(self) -> None:
        """Send every telemetry message whose interval has elapsed (simulated time), per link.

        A message due on several links is built once, so every peer sees the same sample.
        """
        built: dict[str, Any] = {}
        for i, link in enumerate(self.links):
            due = self.next_due[i]
            for name, interval in self.intervals[i].items():
                if interval <= 0 or self.t_s + 1e-9 < due[name]:
                    continue
                due[name] = max(due[name] + interval, self.t_s + 0.5 * interval)
                msg = built.get(name)
                if msg is None:
                    msg = built[name] = self._telemetry(name)
                if msg is not None:
                    link.send(msg)

    def send_message(self, name: str, link: Link | None = None, to: Address | None = None
                     ) -> bool:
        """Send one telemetry message by name (to one peer, or everywhere); False if unknown."""
        msg = self._telemetry(name)
        if msg is None:
            return False
        for lk in [link] if link is not None else self.links:
            lk.send(msg, to)
        return True

    def _telemetry(self, name: str) -> Any:
        """The message ``name`` for the current state, or None if we do not provide it."""
        mav = self.link.mav
        qw, qx, qy, qz, p, q, r, tx, ty, tz = self.state
        noise_a = self.params["SIM_NOISE_ATT"] if self.cfg.noise else 0.0
        noise_g = self.params["SIM_NOISE_GYR"] if self.cfg.noise else 0.0
        if name == "HEARTBEAT":
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.armed:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            status = (mavlink.MAV_STATE_CRITICAL if self.failsafe else
                      mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY)
            msg = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, _AUTOPILOT[self.cfg.flavor],
                                       base, 0, status)
        elif name == "ATTITUDE":
            roll, pitch, yaw = euler_of(qw, qx, qy, qz)
            msg = mav.attitude_encode(self._ms(), roll + noise_a * self._gauss(),
                                      pitch + noise_a * self._gauss(),
                                      yaw + noise_a * self._gauss(), p + noise_g * self._gauss(),
                                      q + noise_g * self._gauss(), r + noise_g * self._gauss())
        elif name == "ATTITUDE_QUATERNION":
            msg = mav.attitude_quaternion_encode(self._ms(), qw, qx, qy, qz, p, q, r,
                                                 [0.0, 0.0, 0.0, 0.0])
        elif name == "HIGHRES_IMU":
            gx = 2 * (qx * qz - qw * qy) * _G
            gy = 2 * (qy * qz + qw * qx) * _G
            gz = (1 - 2 * (qx * qx + qy * qy)) * _G
            msg = mav.highres_imu_encode(int(self.t_s * 1e6), -gx, -gy, -gz,
                                         p + noise_g * self._gauss(), q + noise_g * self._gauss(),
                                         r + noise_g * self._gauss(), 0.2, 0.0, 0.4, 1013.25,
                                         0.0, 0.0, 20.0, 0b111111)
        elif name == "ACTUATOR_CONTROL_TARGET":
            tm = self.bp.tmax
            msg = mav.actuator_control_target_encode(
                int(self.t_s * 1e6), 0, [tx / tm[0], ty / tm[1], tz / tm[2], 0, 0, 0, 0, 0])
        elif name == "SYS_STATUS":
            msg = mav.sys_status_encode(0, 0, 0, 100, 12600, -1, -1, 0, 0,
                                        *(min(v, 65535) for v in (
                                            self.bad_frames, self.stats.bad_setpoints,
                                            self.signing_refused, self.stats.handler_errors)))
        elif name == "SYSTEM_TIME":
            msg = mav.system_time_encode(int(time.time() * 1e6), self._ms())
        elif name == "AUTOPILOT_VERSION":
            caps = mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | (
                mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self.cfg.flavor == "px4"
                else mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
            msg = mav.autopilot_version_encode(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                               1)
        else:
            return None
        return msg

    # -- parameters -------------------------------------------------------------------
    def _encode_value(self, i: int) -> float:
        d = self.params.defs[i]
        v = self.params.values[i]
        if d.ptype == INT32 and self.cfg.flavor == "px4":  # bytewise encoding
            return float(struct.unpack("<f", struct.pack("<i", int(v)))[0])
        return v

    def _decode_value(self, raw: float, ptype: int) -> float:
        if ptype == INT32 and self.cfg.flavor == "px4":
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return raw

    def send_param(self, i: int, link: Link | None = None, to: Address | None = None) -> None:
        """PARAM_VALUE for parameter index ``i`` (to one peer, or broadcast on every link)."""
        d = self.params.defs[i]
        msg = self.link.mav.param_value_encode(d.name.encode(), self._encode_value(i), d.ptype,
                                               len(self.params), i)
        for lk in [link] if link is not None else self.links:
            lk.send(msg, to)

    def _handle_param_set(self, msg: Any, addr: Address, link: Link) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
        if name not in self.params.index:
            # no value to echo: answer with NaN and index 65535 so a client knows at once
            self.stats.params_refused += 1
            self.statustext(f"param refused: unknown {name}"[:50], mavlink.MAV_SEVERITY_WARNING)
            link.send(link.mav.param_value_encode(
                name.encode()[:16], math.nan, int(msg.param_type), len(self.params), 65535), addr)
            return
        value = self._decode_value(float(msg.param_value), int(msg.param_type))
        why = self.params.set(name, value, int(msg.param_type))
        if why:
            self.stats.params_refused += 1
            self.statustext(f"param refused: {why}"[:50], mavlink.MAV_SEVERITY_WARNING)
        else:
            self.stats.params_set += 1
        self.send_param(self.params.index[name])  # a change is broadcast

    # -- commands ---------------------------------------------------------------------
    def _ack(self, cmd: int, result: int, link: Link, addr: Address, param2: int = 0) -> None:
        """COMMAND_ACK addressed to the one who sent the command (its target fields)."""
        link.send(link.mav.command_ack_encode(cmd, result, 0, param2, *self._requester), addr)

    def reset_state(self, roll: float, pitch: float, yaw: float, p: float = 0.0,
                    q: float = 0.0, r: float = 0.0) -> None:
        """Put the vehicle at an attitude (rad) and body rates (rad/s); actuators at rest."""
        self.state = initial_state(roll, pitch, yaw, p, q, r)
        self.yaw_hold = 0.0  # the setpoint stays level, heading 0: the paper's zero reference
        self.cascade.reset()
        self.torque_cmd_nm = (0.0, 0.0, 0.0)
        self._t_ctrl = self.t_s

    def _handle_command(self, msg: Any, addr: Address, link: Link) -> None:
        self.stats.commands += 1
        self._requester = (msg.get_srcSystem(), msg.get_srcComponent())
        cmd = int(msg.command)
        ok, fail, unsup = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED,
                           mavlink.MAV_RESULT_UNSUPPORTED)
        if msg.get_type() == "COMMAND_INT":
            vals = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                    float(msg.y), msg.z]
        else:
            vals = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                    msg.param7]
        li = self.links.index(link)
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if vals[0] not in (0.0, 1.0):  # NaN, infinite or another value: not a request
                self._ack(cmd, fail, link, addr)
                return
            was_armed, self.armed = self.armed, vals[0] == 1.0
            if not self.armed:  # a flight ends: no offboard history, no failsafe
                self.last_setpoint_s = None
                self.failsafe = False
            if self.armed and not was_armed:
                self.yaw_hold = euler_of(*self.state[:4])[2]
                self.cascade.reset()
                self.stats.setpoints_armed = 0
                self.stats.stale_armed = 0
                self._last_setpoint_us = 0
            n = self.stats.setpoints_armed
            self.statustext("armed" if self.armed else
                            f"disarmed: {n} setpoints applied, {self.stats.stale_armed} stale")
            self._ack(cmd, ok, link, addr, 0 if self.armed else n)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _NAME_OF.get(int(vals[0])) if math.isfinite(vals[0]) else None
            us = vals[1]
            if name is None or not (math.isfinite(us) and us >= -1):
                self._ack(cmd, fail, link, addr)
                return
            self.intervals[li][name] = (DEFAULT_INTERVALS_S[name] if us == 0 else
                                        0.0 if us < 0 else self._clamp_interval(us * 1e-6))
            self.next_due[li][name] = self.t_s
            self._ack(cmd, ok, link, addr)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            name = {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "AUTOPILOT_VERSION",
                    **_NAME_OF}.get(int(vals[0])) if math.isfinite(vals[0]) else None
            self._ack(cmd, ok if name else fail, link, addr)
            if name:
                self.send_message(name, link, addr)
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, ok, link, addr)
            self.send_message("AUTOPILOT_VERSION", link, addr)
        elif cmd == mavlink.MAV_CMD_PREFLIGHT_STORAGE:
            # "save the parameters" (as PX4 does); the simulated vehicle holds them in memory
            self._ack(cmd, ok if vals[0] == 1.0 else unsup, link, addr)
        elif cmd == MAV_CMD_RESET_STATE:
            if not (all(math.isfinite(v) for v in vals[:6])
                    and abs(vals[0]) <= math.pi and abs(vals[1]) <= math.pi / 2
                    and abs(vals[2]) <= math.pi
                    and all(abs(v) <= _MAX_RESET_RATE_RAD_S for v in vals[3:6])):
                self._ack(cmd, fail, link, addr)
                return
            self.reset_state(*[float(v) for v in vals[:6]])
            self._last_setpoint_us = 0
            self._ack(cmd, ok, link, addr, self._ms())
            self.statustext(f"reset: roll {vals[0]:.3f} pitch {vals[1]:.3f} yaw {vals[2]:.3f}")
        else:
            self._ack(cmd, unsup, link, addr)
        if self.cfg.lockstep:
            self.send_message("ATTITUDE", link, addr)

    # -- dispatch ---------------------------------------------------------------------
    def handle(self, msg: Any, addr: Address, link: Link | None = None) -> bool:
        """Process one received message; True when it is a lockstep tick."""
        link = link or self.link
        t = msg.get_type()
        if t == "SET_ACTUATOR_CONTROL_TARGET":
            if msg.group_mlx != 0 or msg.target_system not in (0, self.link.source_system):
                return False
            c = msg.controls
            if not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in c[:3]):
                self.stats.bad_setpoints += 1
                return False
            stamp = int(msg.time_usec)
            if stamp and self._last_setpoint_us - 1_000_000 < stamp <= self._last_setpoint_us:
                self.stats.stale_setpoints += 1  # a duplicate, or overtaken by a newer one
                self.stats.stale_armed += 1
                return False
            self._last_setpoint_us = stamp
            self.offboard_cmd = (float(c[0]), float(c[1]), float(c[2]))
            self.last_setpoint_s = self.t_s
            self.stats.setpoints += 1
            self.stats.setpoints_armed += 1
            if msg.time_usec:
                self.stats.latency_us.append(time.monotonic() * 1e6 - msg.time_usec)
            if not self.cfg.lockstep:
                self._apply_now()
            return True
        if t == "SYSTEM_TIME":
            return True
        mine = getattr(msg, "target_system", 0) in (0, self.link.source_system)
        if t in ("COMMAND_LONG", "COMMAND_INT") and mine:
            self._handle_command(msg, addr, link)
        elif t == "PARAM_REQUEST_LIST" and mine:
            if len(self.param_queue) < _PARAM_LISTS_QUEUED * len(self.params):
                self.param_queue.extend((i, link, addr) for i in range(len(self.params)))
        elif t == "PARAM_REQUEST_READ" and mine:
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
            i = int(msg.param_index)
            if i < 0:
                i = self.params.index.get(name, -1)
            if 0 <= i < len(self.params):
                self.send_param(i, link, addr)
        elif t == "PARAM_SET" and mine:
            self._handle_param_set(msg, addr, link)
        elif t == "PING" and msg.target_system == 0:
            link.send(ping_reply(link.mav, msg), addr)
        elif t == "TIMESYNC":
            reply = timesync_reply(link.mav, msg, int(self.t_s * 1e9))
            if reply is not None:
                link.send(reply, addr)
        elif t == "FILE_TRANSFER_PROTOCOL" and msg.target_system in (0, self.link.source_system):
            link.send(ftp_nak(link.mav, msg), addr)
        elif t == "REQUEST_DATA_STREAM" and mine:
            li = self.links.index(link)
            for name, interval in data_stream_intervals(msg, tuple(DEFAULT_INTERVALS_S)).items():
                self.intervals[li][name] = self._clamp_interval(interval) if interval else 0.0
                self.next_due[li][name] = self.t_s
        return False

    def handle_safely(self, msg: Any, addr: Address, link: Link) -> bool:
        """:meth:`handle`, counting (not raising) an error in handling one message."""
        try:
            return self.handle(msg, addr, link)
        except Exception:  # noqa: BLE001 - hostile input must not stop the vehicle
            self.stats.handler_errors += 1
            return False

    def _clamp_interval(self, interval_s: float) -> float:
        """No stream faster than the physics (one message per physics step)."""
        return max(interval_s, 1.0 / self.cfg.physics_hz)

    def _apply_now(self) -> None:
        """Real-time mode: a fresh offboard setpoint takes effect at once."""
        if self.armed:
            self._control()

    def _drain_params(self) -> None:
        for _ in range(_PARAM_PACE):
            if not self.param_queue:
                return
            i, link, addr = self.param_queue.popleft()
            self.send_param(i, link, addr)

    def _poll(self, timeout_s: float) -> list[tuple[Any, Address, Link]]:
        """Messages from every link: those queued, or the first to arrive within the timeout."""
        out = [(m, a, lk) for lk in self.links for m, a in lk.recv(0.0)]
        if not out and timeout_s > 0:
            ready, _, _ = select.select(self.links, [], [], timeout_s)
            out = [(m, a, lk) for lk in ready for m, a in lk.recv(0.0)]
        return out

    def _emit_batched(self) -> None:
        for lk in self.links:
            lk.begin_batch()
        self.emit_due()
        for lk in self.links:
            lk.flush()

    # -- loops ------------------------------------------------------------------------
    def run(self, stop: Callable[[], bool] = lambda: False) -> None:
        """Serve until ``stop()`` is true (checked at least every 0.1 s)."""
        if self.cfg.lockstep:
            for iv in self.intervals:
                iv["HEARTBEAT"] = 0.0  # sent on the wall clock instead
            self._run_lockstep(stop)
        else:
            self._run_realtime(stop)

    def _run_realtime(self, stop: Callable[[], bool]) -> None:
        dt = 1.0 / self.cfg.physics_hz
        start = self.clock()
        while self.running and not stop():
            now = self.clock()
            target = now - start
            if self.t_s + dt <= target:
                behind = target - self.t_s
                if behind > 0.5:  # the process was stalled: skip ahead, do not spiral
                    self.t_s = target - dt
                while self.t_s + dt <= target:
                    self.advance(dt)
                self._emit_batched()
            wait = max(0.0, start + self.t_s + dt - self.clock())
            for msg, addr, link in self._poll(0.0 if self.param_queue else min(wait, 0.1)):
                self.handle_safely(msg, addr, link)
            self._drain_params()

    def _run_lockstep(self, stop: Callable[[], bool]) -> None:
        next_hb = self.clock()
        timeout_s = self.cfg.lockstep_timeout_s
        last_tick = self.clock()
        while self.running and not stop():
            if self.clock() >= next_hb:  # heartbeats keep the wall clock, not the sim's
                self.send_message("HEARTBEAT")
                next_hb = self.clock() + 1.0
            ticks = 0
            wait = 0.0 if self.param_queue else (min(0.1, timeout_s) if timeout_s else 0.1)
            for msg, addr, link in self._poll(wait):
                if self.handle_safely(msg, addr, link):
                    ticks += 1
            if ticks:
                last_tick = self.clock()
            elif timeout_s and self.armed and self.clock() - last_tick >= timeout_s:
                last_tick = self.clock()
                if self.last_setpoint_s is None:  # the first ATTITUDE was lost: offer again
                    self.send_message("ATTITUDE")
                else:  # a lost packet: the loop holds its last setpoint for a period
                    ticks = 1
                    self.stats.held_periods += 1
            for _ in range(ticks):
                self.advance(self.control_period_s)
                self._emit_batched()
            self._drain_params()

    def summary(self) -> str:
        """One line for the end of a run."""
        s = self.stats
        return (f"sitl-bridge sim: {self.t_s:.2f} s simulated, {s.steps} physics steps, "
                f"{s.setpoints} setpoints ({s.bad_setpoints} refused), {s.commands} commands, "
                f"{s.params_set} parameters set ({s.params_refused} refused), "
                f"{s.failsafes} failsafes, {self.bad_frames} bad frames, "
                f"{s.stale_setpoints} duplicate or reordered setpoints, "
                f"{self.signing_refused} frames refused by signing, "
                f"{s.handler_errors} handler errors")
