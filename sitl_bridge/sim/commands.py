"""COMMAND_LONG / COMMAND_INT: arm and disarm, message intervals, message requests, and the
reset to an initial condition (``MAV_CMD_USER_1``), each answered with COMMAND_ACK.

Reset: params 1-3 = roll, pitch, yaw (rad), params 4-6 = body rates p, q, r (rad/s); the
ACK carries the vehicle time of the reset (ms) in ``result_param2``.

New flight (``MAV_CMD_USER_2``, 31011, as COMMAND_INT so the seed is an exact integer): the
running vehicle becomes what a freshly started one would be, for a campaign's warm worker.
param1-3 = Ixx, Iyy, Izz (kg m^2), param4 = rotor angular momentum Jr Omega_r (N m s),
z = actuator time constant (s), each NaN for the started airframe's value; x = noise seed.
Disarmed, level and at rest, simulated time 0, noise restarted from the seed, every stream
due at once, no offboard history. The served parameters are not touched (set them with
PARAM_SET).
"""

from __future__ import annotations

import math
from typing import Any

from ..link.transport import Address, Link, mavlink
from .body import Body
from .config import (
    DEFAULT_INTERVALS_S,
    MAV_CMD_NEW_FLIGHT,
    MAV_CMD_RESET_STATE,
    NAME_OF,
    Stats,
    VehicleConfig,
)
from .offboard import OffboardInput
from .physics import BodyParams
from .telemetry import Telemetry

__all__ = ["Commands", "MAX_RESET_RATE_RAD_S"]

#: A reset may ask for at most this body rate, rad/s.
MAX_RESET_RATE_RAD_S = 50.0


class Commands:
    """Carries out commands on the body, the telemetry and the offboard input."""

    def __init__(self, cfg: VehicleConfig, body: Body, telemetry: Telemetry,
                 offboard: OffboardInput, stats: Stats, links: list[Link], announce: Any
                 ) -> None:
        self.cfg = cfg
        self.body = body
        self.telemetry = telemetry
        self.offboard = offboard
        self.stats = stats
        self.links = links
        self.announce = announce
        self._requester = (0, 0)

    def _ack(self, cmd: int, result: int, link: Link, addr: Address, param2: int = 0) -> None:
        """COMMAND_ACK addressed to the one who sent the command (its target fields)."""
        link.send(link.mav.command_ack_encode(cmd, result, 0, param2, *self._requester), addr)

    def clamp_interval(self, interval_s: float) -> float:
        """No stream faster than the physics (one message per physics step)."""
        return max(interval_s, 1.0 / self.cfg.physics_hz)

    def handle(self, msg: Any, addr: Address, link: Link) -> None:
        """One COMMAND_LONG or COMMAND_INT addressed to us."""
        self.stats.commands += 1
        self._requester = (msg.get_srcSystem(), msg.get_srcComponent())
        cmd = int(msg.command)
        fail = mavlink.MAV_RESULT_DENIED
        if msg.get_type() == "COMMAND_INT":
            vals = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                    float(msg.y), msg.z]
        else:
            vals = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                    msg.param7]
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._arm(cmd, vals, link, addr)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = NAME_OF.get(int(vals[0])) if math.isfinite(vals[0]) else None
            us = vals[1]
            if name is None or not (math.isfinite(us) and us >= -1):
                self._ack(cmd, fail, link, addr)
                return
            interval = (DEFAULT_INTERVALS_S[name] if us == 0 else
                        0.0 if us < 0 else self.clamp_interval(us * 1e-6))
            self.telemetry.set_interval(self.links.index(link), addr, name, interval)
            self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, link, addr)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            name = {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "AUTOPILOT_VERSION",
                    **NAME_OF}.get(int(vals[0])) if math.isfinite(vals[0]) else None
            self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED if name else fail, link, addr)
            if name:
                self.telemetry.send_message(name, link, addr)
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, link, addr)
            self.telemetry.send_message("AUTOPILOT_VERSION", link, addr)
        elif cmd == mavlink.MAV_CMD_PREFLIGHT_STORAGE:
            # "save the parameters" (as PX4 does); the simulated vehicle holds them in memory
            self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED if vals[0] == 1.0
                      else mavlink.MAV_RESULT_UNSUPPORTED, link, addr)
        elif cmd == MAV_CMD_RESET_STATE:
            self._reset(cmd, vals, link, addr)
        elif cmd == MAV_CMD_NEW_FLIGHT and msg.get_type() == "COMMAND_INT":
            self._new_flight(cmd, msg, link, addr)
        else:
            self._ack(cmd, mavlink.MAV_RESULT_UNSUPPORTED, link, addr)
        if self.cfg.lockstep:  # the peer's next tick answers this sample
            self.telemetry.send_message("ATTITUDE", link, addr)

    def _arm(self, cmd: int, vals: list[float], link: Link, addr: Address) -> None:
        if vals[0] not in (0.0, 1.0):  # NaN, infinite or another value: not a request
            self._ack(cmd, mavlink.MAV_RESULT_DENIED, link, addr)
            return
        was_armed = self.body.armed
        self.body.arm(vals[0] == 1.0)
        if self.body.armed and not was_armed:
            self.stats.setpoints_armed = 0
            self.stats.stale_armed = 0
            self.offboard.forget()
        n = self.stats.setpoints_armed
        self.announce("armed" if self.body.armed else
                      f"disarmed: {n} setpoints applied, {self.stats.stale_armed} stale",
                      mavlink.MAV_SEVERITY_INFO)
        self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, link, addr, 0 if self.body.armed else n)

    def _reset(self, cmd: int, vals: list[float], link: Link, addr: Address) -> None:
        if not (all(math.isfinite(v) for v in vals[:6])
                and abs(vals[0]) <= math.pi and abs(vals[1]) <= math.pi / 2
                and abs(vals[2]) <= math.pi
                and all(abs(v) <= MAX_RESET_RATE_RAD_S for v in vals[3:6])):
            self._ack(cmd, mavlink.MAV_RESULT_DENIED, link, addr)
            return
        self.body.reset_state(*[float(v) for v in vals[:6]])
        self.offboard.forget()
        self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, link, addr, self.body.ms())
        self.announce(f"reset: roll {vals[0]:.3f} pitch {vals[1]:.3f} yaw {vals[2]:.3f}",
                      mavlink.MAV_SEVERITY_INFO)

    def _new_flight(self, cmd: int, msg: Any, link: Link, addr: Address) -> None:
        base = BodyParams.of(self.cfg.airframe)
        given = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
                 float(msg.z)]
        ixx, iyy, izz, h, tau = (b if math.isnan(v) else v for v, b in zip(
            given, (base.ixx, base.iyy, base.izz, base.h_rotor, base.tau_s), strict=True))
        if not (all(math.isfinite(v) for v in (ixx, iyy, izz, h, tau))
                and min(ixx, iyy, izz) > 0 and tau >= 0):
            self._ack(cmd, mavlink.MAV_RESULT_DENIED, link, addr)
            return
        self.body.new_flight(BodyParams(ixx, iyy, izz, h, base.tmax, tau))
        self.telemetry.restart(int(msg.x))
        self.offboard.forget()
        self.stats.setpoints_armed = 0
        self.stats.stale_armed = 0
        self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, link, addr)
