"""The simulated MAVLink quadrotor, in parts that can be read and tested alone.

Identity sysid 1, compid 1 (autopilot). Control modes:

* **onboard** (default): the PX4-style cascade of :mod:`sitl_bridge.sim.onboard`, driven by the
  served parameters, holds level attitude: roll = pitch = 0 and yaw = the yaw at arming,
  0 after a reset (the paper's zero reference), the current yaw on entering failsafe;
* **offboard torque**: ``SET_ACTUATOR_CONTROL_TARGET`` group 0, ``controls[0..2]`` =
  normalized roll, pitch, yaw torque in [-1, 1]. If no setpoint arrives for ``SIM_WDOG_S``
  (default 0.2 s) the vehicle fails safe to the onboard loop holding level, says so with
  STATUSTEXT, and returns to offboard when setpoints come back.

Hostile input: frames that fail to parse are counted (``SYS_STATUS.errors_count1``); refused
setpoints (NaN, infinite, outside [-1, 1]) are never applied (``errors_count2``); frames refused
by signing are counted by cause (``errors_count3`` = all of them); a message whose handling
raised is counted (``errors_count4``) instead of stopping the vehicle. Duplicated setpoints
(same ``time_usec``) and ones older than the newest by less than 1 s (reordered) are not
applied. Disarming answers with the number of setpoints applied since arming in the ACK's
``result_param2``, and a STATUSTEXT gives that and the stale ones (duplicates, reordered), so
a flight log records how many were lost on the way.

The parts, each its own module:

========================  ===================================================================
:mod:`.body`              physics stepping, onboard cascade or offboard torque, failsafe
:mod:`.telemetry`         streams per peer (what each asked for), building the messages
:mod:`.param_server`      PARAM_REQUEST_LIST / _READ, PARAM_SET
:mod:`.commands`          arm, message intervals and requests, reset to an initial condition
:mod:`.offboard`          setpoints checked (range, duplicates, reordering) before use
:mod:`.vehicle`           dispatch and the real-time and lockstep loops
========================  ===================================================================

Nothing here imports the streamer, the recorder or the campaign.
"""

from __future__ import annotations

from .config import (
    DEFAULT_INTERVALS_S,
    MAV_CMD_NEW_FLIGHT,
    MAV_CMD_RESET_STATE,
    Stats,
    VehicleConfig,
)
from .vehicle import Vehicle

__all__ = ["VehicleConfig", "Vehicle", "Stats", "MAV_CMD_RESET_STATE", "MAV_CMD_NEW_FLIGHT",
           "DEFAULT_INTERVALS_S"]
