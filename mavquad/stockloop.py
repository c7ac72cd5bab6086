"""Each flight stack's attitude loop, filled from its parameters: what a stack design designs for.

``mavquad design --stack px4`` designs for the loop PX4 runs on the vehicle its SITL flies
(SIH), with the stock filters left on: one :class:`StackLoop`, carried in the design
document, rebuilt from a vehicle's or a log's parameters by the bridge's check, and turned
per axis into a :class:`mavquad.stackloop.AxisLoop`. Where a setting is absent from the
parameters, the stack's stock value (:data:`STOCK_SETTINGS`) stands in.

PX4 v1.17.0 with SIH, per axis (``../shared/sitl/LOOPS.md`` maps the source):

* the loop at 250 Hz: SIH steps the physics and the sensors at ``IMU_INTEG_RATE`` 250 Hz
  in SITL (``src/modules/simulation/simulator_sih/sih.cpp``), and the rate and attitude
  controllers run on every gyro sample;
* the gyro low-pass ``IMU_GYRO_CUTOFF`` (stock 40 Hz), a second-order Butterworth biquad
  in the rate feedback (``src/modules/sensors/vehicle_angular_velocity/``);
* on yaw, the first-order torque low-pass ``MC_YAW_TQ_CUTOFF`` (stock 2 Hz,
  ``src/modules/mc_rate_control/MulticopterRateControl.cpp``);
* the rate integral ``MC_*RATE_I`` after the output (``src/lib/rate_control/rate_control.cpp``);
  a design's export sets it to 0;
* SIH's motors: a first-order lag ``SIH_T_TAU`` stepped by forward Euler, the rate from the
  new torque, the attitude from the old rate.

Measured on an autopilot flight (docs/stacks.md, "Each stack's loop as it runs"): this model
put pitch, yaw and roll 0.008, 0.008 and 0.06 rad/s from the identified poles.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .errors import DesignInputError
from .stackloop import AxisLoop, MotorModel

__all__ = ["StackLoop", "STOCK_SETTINGS", "LOOP_RATE_HZ", "SETTING_WHAT", "stack_loop",
           "stack_loop_from_dict"]

#: The loop settings a stack design assumes, at each stack's stock values (PX4 v1.17.0's
#: own defaults, read from ``logs/px4-sih-design.ulg``'s default parameters).
STOCK_SETTINGS: dict[str, dict[str, float]] = {
    "px4": {"IMU_GYRO_CUTOFF": 40.0, "MC_YAW_TQ_CUTOFF": 2.0},
}
#: Each stack's attitude loop rate on its SITL vehicle, Hz.
LOOP_RATE_HZ = {"px4": 250.0}
_MOTOR: dict[str, MotorModel] = {"px4": "euler"}
#: The settings that are filter cutoffs (Hz), which ``--filter-tolerance`` widens.
CUTOFFS = frozenset({"IMU_GYRO_CUTOFF", "MC_YAW_TQ_CUTOFF"})
#: What each setting is, for messages and parameter files.
SETTING_WHAT = {
    "IMU_GYRO_CUTOFF": "second-order gyro low-pass in the rate feedback, Hz (src/modules/"
                       "sensors/vehicle_angular_velocity/VehicleAngularVelocity.cpp)",
    "MC_YAW_TQ_CUTOFF": "first-order low-pass on the yaw torque setpoint, Hz (0: off; "
                        "src/modules/mc_rate_control/MulticopterRateControl.cpp)",
}


@dataclass(frozen=True)
class StackLoop:
    """A stack's attitude loop as a design assumes it: its settings, rate and motor model.

    Parameters
    ----------
    stack : str
        "px4".
    settings : mapping of str to float
        The loop settings (stack parameter name -> value, in the stack's units, Hz for the
        cutoffs).
    rate_hz : float
        The loop rate, Hz.
    motor : {"zoh", "euler"}
        How the vehicle's physics steps the actuator lag (:class:`AxisLoop`).
    cutoff_tolerance_rel : float
        Each non-zero filter cutoff may lie within +- this fraction of its setting (the
        design's ``--filter-tolerance``); 0 for the cutoffs exactly as set.
    """

    stack: str
    settings: Mapping[str, float] = field(default_factory=dict)
    rate_hz: float = 250.0
    motor: MotorModel = "euler"
    cutoff_tolerance_rel: float = 0.0

    def __post_init__(self) -> None:
        if self.stack not in STOCK_SETTINGS:
            raise DesignInputError(f"no loop model for stack {self.stack!r}; one of "
                                   f"{', '.join(sorted(STOCK_SETTINGS))}")
        if self.motor not in ("zoh", "euler"):
            raise DesignInputError(f"stack loop motor must be 'zoh' or 'euler', got "
                                   f"{self.motor!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise DesignInputError(f"stack loop rate must be positive, got {self.rate_hz}")
        if not (math.isfinite(self.cutoff_tolerance_rel) and 0 <= self.cutoff_tolerance_rel
                < 1):
            raise DesignInputError(f"filter tolerance must be in [0, 1) (a fraction), got "
                                   f"{self.cutoff_tolerance_rel}")
        for name, value in self.settings.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise DesignInputError(f"{self.stack} loop setting {name} must be a finite "
                                       f"number >= 0, got {value!r}")

    def axis_loop(self, axis: int, i_over_p_1_s: float = 0.0, drag_1_s: float = 0.0
                  ) -> AxisLoop:
        """The loop of ``axis`` (0 roll, 1 pitch, 2 yaw) with the rate integral I / P
        (1/s) and the vehicle's angular damper over its inertia (1/s) given.

        >>> stack_loop("px4").axis_loop(2).output_lp_hz
        2.0
        """
        s = self.settings
        return AxisLoop(self.rate_hz, gyro_lp_hz=float(s.get("IMU_GYRO_CUTOFF", 0.0)),
                        output_lp_hz=float(s.get("MC_YAW_TQ_CUTOFF", 0.0)) if axis == 2
                        else 0.0, i_over_p_1_s=i_over_p_1_s, motor=self.motor,
                        drag_1_s=drag_1_s)

    def loops(self, drag_1_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
              ) -> tuple[AxisLoop, AxisLoop, AxisLoop]:
        """The three axes' loops without a rate integral (a design's export sets I = 0),
        with each axis' angular damper over its inertia (1/s)."""
        return (self.axis_loop(0, drag_1_s=drag_1_s[0]), self.axis_loop(1, drag_1_s=drag_1_s[1]),
                self.axis_loop(2, drag_1_s=drag_1_s[2]))

    def cutoffs(self) -> tuple[str, ...]:
        """The settings that are filter cutoffs and are on (non-zero)."""
        return tuple(n for n in sorted(self.settings) if n in CUTOFFS and self.settings[n] > 0)

    def corners(self) -> tuple[StackLoop, ...]:
        """This loop with every on cutoff at its tolerance's ends, every combination
        (just this loop when the tolerance is 0)."""
        tol = self.cutoff_tolerance_rel
        names = self.cutoffs()
        if tol == 0 or not names:
            return (self,)
        out = []
        for signs in itertools.product((-1.0, 1.0), repeat=len(names)):
            s = dict(self.settings)
            for n, sign in zip(names, signs, strict=True):
                s[n] = self.settings[n] * (1 + sign * tol)
            out.append(replace(self, settings=s))
        return tuple(out)

    def drawn(self, rng: np.random.Generator) -> StackLoop:
        """This loop with every on cutoff drawn uniformly within its tolerance."""
        s = dict(self.settings)
        for n in self.cutoffs():
            s[n] = self.settings[n] * (1 + rng.uniform(-1, 1) * self.cutoff_tolerance_rel)
        return replace(self, settings=s)

    def describe(self) -> str:
        """One line: the stack, its rate, its settings."""
        sets = ", ".join(f"{n} {v:g}" for n, v in sorted(self.settings.items()))
        tol = (f", cutoffs within +-{self.cutoff_tolerance_rel:.0%}"
               if self.cutoff_tolerance_rel else "")
        return (f"{self.stack} loop at {self.rate_hz:g} Hz ({sets}{tol}; motors stepped "
                f"{self.motor})")

    def to_dict(self) -> dict[str, Any]:
        """Mapping for design documents."""
        return {"stack": self.stack, "settings": {n: float(v) for n, v in
                                                  sorted(self.settings.items())},
                "rate_hz": self.rate_hz, "motor": self.motor,
                "cutoff_tolerance_rel": self.cutoff_tolerance_rel}


def stack_loop(stack: str, values: Mapping[str, float] | None = None, *,
               cutoff_tolerance_rel: float = 0.0) -> StackLoop:
    """``stack``'s loop with the settings in ``values`` (a vehicle's or a log's parameters),
    the stock value where one is absent.

    Parameters
    ----------
    stack : str
        "px4".
    values : mapping of str to float, optional
        Parameters; only the loop settings are read.
    cutoff_tolerance_rel : float
        Each filter cutoff within +- this fraction (``--filter-tolerance`` / 100).

    Returns
    -------
    StackLoop
        The loop, its settings filled.

    Raises
    ------
    DesignInputError
        No loop model for ``stack``.
    """
    if stack not in STOCK_SETTINGS:
        raise DesignInputError(f"no loop model for stack {stack!r}; one of "
                               f"{', '.join(sorted(STOCK_SETTINGS))}")
    vals = values or {}
    settings = {n: float(vals.get(n, stock)) for n, stock in STOCK_SETTINGS[stack].items()}
    return StackLoop(stack, settings, LOOP_RATE_HZ[stack], _MOTOR[stack], cutoff_tolerance_rel)


def stack_loop_from_dict(doc: Any, *, source: str = "design") -> StackLoop:
    """The :class:`StackLoop` of a design document's ``stack_loop`` entry.

    Raises
    ------
    DesignInputError
        Malformed entry (the message names the key).
    """
    if not isinstance(doc, dict):
        raise DesignInputError(f"{source}: stack_loop must be an object")
    try:
        return StackLoop(str(doc["stack"]), {str(n): float(v) for n, v in
                                             dict(doc["settings"]).items()},
                         float(doc["rate_hz"]), doc["motor"],
                         float(doc.get("cutoff_tolerance_rel", 0.0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise DesignInputError(f"{source}: malformed stack_loop ({type(exc).__name__}: "
                               f"{exc})") from None
