"""What configures the simulated vehicle, its counters, and the constants its parts share."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from mavquad.airframe import Airframe

from ..link.flavors import Flavor
from ..link.transport import mavlink

__all__ = ["VehicleConfig", "Stats", "MAV_CMD_RESET_STATE", "MAV_CMD_NEW_FLIGHT",
           "DEFAULT_INTERVALS_S",
           "ID_OF", "NAME_OF", "AUTOPILOT"]

MAV_CMD_RESET_STATE = 31010  # MAV_CMD_USER_1
#: A new flight on a running vehicle (MAV_CMD_USER_2, as COMMAND_INT): see
#: :mod:`sitl_bridge.sim.commands`.
MAV_CMD_NEW_FLIGHT = 31011
AUTOPILOT = {"px4": mavlink.MAV_AUTOPILOT_PX4, "ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}
#: Telemetry and its default intervals, s (what a peer that asks for nothing receives).
DEFAULT_INTERVALS_S = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0, "ATTITUDE": 1 / 250,
    "ATTITUDE_QUATERNION": 1 / 250, "HIGHRES_IMU": 1 / 50, "ACTUATOR_CONTROL_TARGET": 1 / 50,
}
ID_OF = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in DEFAULT_INTERVALS_S}
NAME_OF = {v: k for k, v in ID_OF.items()}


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
    #: what the flavor's real stack accepts (``sitl_bridge.params.definitions.store_for``)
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
