"""The two flight stacks a link may reach, and the MAV_PARAM_TYPE values the bridge uses.

Plain constants with no imports, so that every layer may name a stack cheaply (the
parameter definitions, the client's identity of a vehicle, the loop settings).
"""

from __future__ import annotations

from typing import Literal

__all__ = ["Flavor", "FLAVORS", "REAL32", "INT32"]

#: A flight stack: PX4 or ArduPilot (``HEARTBEAT.autopilot`` tells which).
Flavor = Literal["px4", "ardupilot"]
FLAVORS: tuple[Flavor, ...] = ("px4", "ardupilot")

#: MAV_PARAM_TYPE values used here.
REAL32 = 9
INT32 = 6
