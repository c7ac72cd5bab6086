"""The settings of each stack's attitude loop that a design assumes beyond its gains (#27).

A design made for a stack's loop (``mavquad design --stack px4``: the document's
``stack_loop``) assumes that loop's settings, the stock ones unless the designer gave
others: every export carries them all (:func:`assumed_settings`), so a vehicle that takes
the export runs the loop the design was made for, whatever it ran before.

A design without a stack loop (the lumped lag; every document made before #27) assumes the
table below, measured on each real stack (docs/stacks.md, "What a verdict means"). Two
kinds:

* **written**: the design assumes another value than the stack's stock one, so every
  parameter export carries it, and a stock vehicle that takes the export runs the loop the
  design assumed. Measured at the stock values: PX4's 2 Hz yaw-torque low-pass moved the
  yaw pair 0.54 rad/s, and ArduPilot's 2.5 Hz yaw error filter with its rate feed-forward
  (input shaping) made every axis but roll FAIL.
* **checked**: the stock values that the lumped lag stands for (the gyro and rate-target
  filters, the loop rate). ``params upload --design`` reads them on the vehicle and refuses
  before sending anything where they differ (``--force`` uploads anyway).

The stock values are the flown binaries' own defaults, read from the shipped logs
(``logs/px4-sih-design.ulg``'s default parameters, ``logs/ardupilot-json-design.bin``'s
``PARM.Default``). Each source path says where the stack runs the element
(``../shared/sitl/LOOPS.md`` maps them).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from mavquad.stockloop import SETTING_WHAT, STOCK_SETTINGS, StackLoop

from ..errors import LoopMismatch
from ..link.flavors import INT32, REAL32, Flavor

__all__ = ["LoopSetting", "LOOP_SETTINGS", "written_settings", "loop_mismatches",
           "assumed_settings", "LoopMismatch"]


@dataclass(frozen=True)
class LoopSetting:
    """One loop setting: the value the design assumes and the stack's stock value."""

    name: str
    assumed: float
    stock: float
    #: the MAVLink parameter type the simulated vehicle serves it with
    ptype: int
    #: what it is, and where the stack runs it
    what: str
    #: written by every export even at its stock value (a stack-loop design's settings)
    always: bool = False

    @property
    def written(self) -> bool:
        """The export carries it: a stack-loop design's setting, or one the lumped design
        assumes at other than the stock value."""
        return self.always or self.assumed != self.stock


LOOP_SETTINGS: dict[Flavor, tuple[LoopSetting, ...]] = {
    "px4": (
        LoopSetting("MC_YAW_TQ_CUTOFF", 0.0, 2.0, REAL32,
                    "first-order low-pass on the yaw torque setpoint, Hz (0: off; "
                    "src/modules/mc_rate_control/MulticopterRateControl.cpp)"),
        LoopSetting("IMU_GYRO_CUTOFF", 40.0, 40.0, REAL32,
                    "second-order gyro low-pass in the rate feedback, Hz (src/modules/sensors/"
                    "vehicle_angular_velocity/VehicleAngularVelocity.cpp)"),
    ),
    "ardupilot": (
        LoopSetting("ATC_RATE_FF_ENAB", 0.0, 1.0, INT32,
                    "rate feed-forward with input shaping (ATC_INPUT_TC) on the attitude "
                    "target (libraries/AC_AttitudeControl/AC_AttitudeControl.cpp)"),
        LoopSetting("ATC_RAT_YAW_FLTE", 0.0, 2.5, REAL32,
                    "first-order low-pass on the yaw rate error, Hz (0: off; "
                    "libraries/AC_PID/AC_PID.cpp)"),
        LoopSetting("ATC_RAT_RLL_FLTE", 0.0, 0.0, REAL32, "roll rate error low-pass, Hz"),
        LoopSetting("ATC_RAT_PIT_FLTE", 0.0, 0.0, REAL32, "pitch rate error low-pass, Hz"),
        LoopSetting("ATC_RAT_RLL_FLTT", 20.0, 20.0, REAL32,
                    "first-order low-pass on the roll rate target, Hz (AC_PID.cpp)"),
        LoopSetting("ATC_RAT_PIT_FLTT", 20.0, 20.0, REAL32, "pitch rate target low-pass, Hz"),
        LoopSetting("ATC_RAT_YAW_FLTT", 20.0, 20.0, REAL32, "yaw rate target low-pass, Hz"),
        LoopSetting("INS_GYRO_FILTER", 20.0, 20.0, INT32,
                    "second-order gyro low-pass, Hz (libraries/AP_InertialSensor/)"),
        LoopSetting("SCHED_LOOP_RATE", 400.0, 400.0, INT32,
                    "the rate loop's rate, Hz (ArduCopter/Copter.cpp)"),
    ),
}


def assumed_settings(flavor: Flavor, stack_loop: StackLoop | None = None
                     ) -> tuple[LoopSetting, ...]:
    """The loop settings a design assumes on ``flavor``: its stack loop's (every one
    written), or the lumped design's table :data:`LOOP_SETTINGS`.

    Raises
    ------
    LoopMismatch
        The design was made for another stack's loop.
    """
    if stack_loop is None:
        return LOOP_SETTINGS[flavor]
    if stack_loop.stack != flavor:
        raise LoopMismatch(f"the design was made for the {stack_loop.stack} loop, not "
                           f"{flavor}'s: use it with {stack_loop.stack}, or remake it with "
                           f"`mavquad design --stack {flavor}`")
    stock = STOCK_SETTINGS[flavor]
    # written even where equal to the stock value (stock differs from 0 so `written` holds
    # by the flag below): the export brings any vehicle to the loop the design assumed
    return tuple(LoopSetting(n, float(v), float(stock.get(n, v)), REAL32,
                             SETTING_WHAT.get(n, "loop setting"), always=True)
                 for n, v in sorted(stack_loop.settings.items()))


def written_settings(flavor: Flavor, stack_loop: StackLoop | None = None
                     ) -> dict[str, LoopSetting]:
    """The settings every export of ``flavor`` carries, by name."""
    return {s.name: s for s in assumed_settings(flavor, stack_loop) if s.written}


def loop_mismatches(vehicle: Mapping[str, float], flavor: Flavor,
                    uploading: Mapping[str, float] = {},
                    stack_loop: StackLoop | None = None) -> list[str]:
    """Each loop setting the vehicle (after ``uploading`` is applied) runs otherwise than the
    design assumed, named with both values; a setting the vehicle lacks counts.

    >>> got = loop_mismatches({"MC_YAW_TQ_CUTOFF": 2.0, "IMU_GYRO_CUTOFF": 80.0}, "px4",
    ...                       {"MC_YAW_TQ_CUTOFF": 0.0})
    >>> [m.split(" (")[0] for m in got]
    ['IMU_GYRO_CUTOFF is 80 on the vehicle; the design assumed 40']
    """
    out = []
    for s in assumed_settings(flavor, stack_loop):
        value = uploading.get(s.name, vehicle.get(s.name))
        if value is None:
            out.append(f"{s.name} is absent on the vehicle; the design assumed {s.assumed:g} "
                       f"({s.what})")
        elif abs(float(value) - s.assumed) > 1e-6 * max(1.0, abs(s.assumed)):
            out.append(f"{s.name} is {float(value):g} on the vehicle; the design assumed "
                       f"{s.assumed:g} ({s.what})")
    return out
