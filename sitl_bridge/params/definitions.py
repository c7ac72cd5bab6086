"""Parameter definitions the simulated vehicle serves, and the store that validates sets.

Defaults and ranges are the flight stacks' documented ones:

* PX4: ``src/modules/mc_att_control/mc_att_control_params.yaml`` and
  ``src/modules/mc_rate_control/mc_rate_control_params.yaml`` (PX4-Autopilot main).
  A missing ``max`` there means unbounded above.
* ArduPilot: the ``@Range`` docs of ``AC_AttitudeControl.cpp`` (ATC_ANG_*_P 3-12, default
  4.5) and ``AC_AttitudeControl_Multi.cpp`` / ``.h`` (ATC_RAT_* ranges and defaults).

The ``SIM_*`` parameters are the simulator's own.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from ..link.flavors import FLAVORS, INT32, REAL32, Flavor
from .loopsettings import LOOP_SETTINGS

__all__ = ["ParamDef", "ParamStore", "definitions", "FLAVORS", "Flavor", "REAL32", "INT32",
           "SIM_PREFIX", "store_for"]


@dataclass(frozen=True)
class ParamDef:
    """One parameter: name (<= 16 chars), default, range (None = unbounded), MAVLink type."""

    name: str
    default: float
    lo: float | None
    hi: float | None
    ptype: int = REAL32
    units: str = ""

    def check(self, value: float) -> str:
        """Why ``value`` is refused ("" if accepted)."""
        if not math.isfinite(value):
            return f"{self.name}: value {value} is not finite"
        if self.ptype == INT32 and value != int(value):
            return f"{self.name}: {value} is not an integer"
        # compare as float32, as the value is stored and sent: float32(0.01) < 0.01
        v = as_float32(value) if self.ptype == REAL32 else value
        if self.lo is not None and v < as_float32(self.lo):
            return f"{self.name}: {value:g} is below the minimum {self.lo:g}"
        if self.hi is not None and v > as_float32(self.hi):
            return f"{self.name}: {value:g} is above the maximum {self.hi:g}"
        return ""


def _px4() -> list[ParamDef]:
    out = [ParamDef("MC_ROLL_P", 4.0, 0.0, 12.0, units="1/s"),
           ParamDef("MC_PITCH_P", 4.0, 0.0, 12.0, units="1/s"),
           ParamDef("MC_YAW_P", 2.8, 0.0, 5.0, units="1/s"),
           ParamDef("MC_YAW_WEIGHT", 0.4, 0.0, 1.0)]
    rate = {"ROLL": (0.15, 0.5, 0.2, 0.003, 0.01), "PITCH": (0.15, 0.6, 0.2, 0.003, None),
            "YAW": (0.2, 0.6, 0.1, 0.0, None)}
    for axis, (p, p_max, i, d, d_max) in rate.items():
        p_min = 0.0 if axis == "YAW" else 0.01
        out += [ParamDef(f"MC_{axis}RATE_P", p, p_min, p_max, units="1/(rad/s)"),
                ParamDef(f"MC_{axis}RATE_I", i, 0.0, None),
                ParamDef(f"MC_{axis}RATE_D", d, 0.0, d_max),
                ParamDef(f"MC_{axis}RATE_FF", 0.0, 0.0, None),
                ParamDef(f"MC_{axis}RATE_K", 1.0, 0.01, 5.0)]
    return out


def _ardupilot() -> list[ParamDef]:
    out = [ParamDef(f"ATC_ANG_{a}_P", 4.5, 3.0, 12.0, units="1/s") for a in ("RLL", "PIT", "YAW")]
    for a in ("RLL", "PIT"):
        out += [ParamDef(f"ATC_RAT_{a}_P", 0.135, 0.01, 0.5, units="1/(rad/s)"),
                ParamDef(f"ATC_RAT_{a}_I", 0.135, 0.01, 2.0),
                ParamDef(f"ATC_RAT_{a}_D", 0.0036, 0.0, 0.05),
                ParamDef(f"ATC_RAT_{a}_FF", 0.0, 0.0, 0.5)]
    out += [ParamDef("ATC_RAT_YAW_P", 0.18, 0.1, 2.5, units="1/(rad/s)"),
            ParamDef("ATC_RAT_YAW_I", 0.018, 0.01, 1.0),
            ParamDef("ATC_RAT_YAW_D", 0.0, 0.0, 0.02),
            ParamDef("ATC_RAT_YAW_FF", 0.0, 0.0, 0.5)]
    return out


def _loop(flavor: Flavor) -> list[ParamDef]:
    """The loop settings of :mod:`sitl_bridge.params.loopsettings`, at the stack's stock values, so
    that uploads and their checks behave as on the stack. Our vehicle's own loop runs none of
    these filters: its cascade is the design's loop (the lumped lag they stand for)."""
    return [ParamDef(s.name, s.stock, 0.0, None, s.ptype) for s in LOOP_SETTINGS[flavor]]


def _sim() -> list[ParamDef]:
    return [ParamDef("SIM_WDOG_S", 0.2, 0.02, 10.0, units="s"),
            ParamDef("SIM_NOISE_ATT", 0.002, 0.0, 0.5, units="rad"),
            ParamDef("SIM_NOISE_GYR", 0.01, 0.0, 5.0, units="rad/s"),
            ParamDef("SIM_CTRL_HZ", 250, 10, 2000, INT32, "Hz")]


def definitions(flavor: Flavor) -> list[ParamDef]:
    """Every parameter the vehicle of ``flavor`` serves, in index order."""
    if flavor == "px4":
        return _px4() + _loop("px4") + _sim()
    if flavor == "ardupilot":
        return _ardupilot() + _loop("ardupilot") + _sim()
    raise ValueError(f"unknown flavor {flavor!r}; use px4 or ardupilot")


def as_float32(value: float) -> float:
    """The value a float32 parameter actually holds (beyond float32's range: infinite)."""
    try:
        return float(struct.unpack("<f", struct.pack("<f", value))[0])
    except OverflowError:
        return math.copysign(math.inf, value)


#: Prefix of the simulator's own parameters: always validated (no real stack serves them).
SIM_PREFIX = "SIM_"


class ParamStore:
    """Values of a list of parameters, by name and index, validated on set.

    ``strict`` (the default) refuses values outside the documented range and non-finite
    values. Without it the store treats the flight stack's parameters as the real stacks do
    (measured on PX4 v1.17.0 and ArduPilot 4.7.0-dev SITL, ``../shared/sitl/README.md``):
    any finite value is accepted, range or not, and ``allow_non_finite`` (PX4) accepts NaN
    and infinities too. The type must match either way, an integer must be whole, and the
    simulator's own ``SIM_*`` parameters are always validated.
    """

    def __init__(self, defs: list[ParamDef], strict: bool = True,
                 allow_non_finite: bool = False) -> None:
        self.strict = strict
        self.allow_non_finite = allow_non_finite
        self.defs = list(defs)
        self.index = {d.name: i for i, d in enumerate(self.defs)}
        self.values = [as_float32(d.default) if d.ptype == REAL32 else float(d.default)
                       for d in self.defs]

    def __len__(self) -> int:
        return len(self.defs)

    def __getitem__(self, name: str) -> float:
        return self.values[self.index[name]]

    def set(self, name: str, value: float, ptype: int) -> str:
        """Set a value; returns why it was refused ("" when accepted)."""
        if name not in self.index:
            return f"{name}: unknown parameter"
        i = self.index[name]
        d = self.defs[i]
        if ptype != d.ptype:
            return f"{name}: type {ptype} does not match the parameter's type {d.ptype}"
        if self.strict or name.startswith(SIM_PREFIX):
            why = d.check(value)
        elif not math.isfinite(value):
            why = "" if self.allow_non_finite and d.ptype == REAL32 else d.check(value)
        elif d.ptype == INT32 and value != int(value):
            why = d.check(value)
        else:
            why = ""
        if why:
            return why
        self.values[i] = as_float32(value) if d.ptype == REAL32 else float(int(value))
        return ""


def store_for(flavor: Flavor, strict: bool = False) -> ParamStore:
    """The parameter store of a simulated ``flavor`` vehicle.

    By default with the real stack's PARAM_SET semantics: out-of-range values accepted,
    and on PX4 NaN and infinities too; ``strict`` refuses both.
    """
    return ParamStore(definitions(flavor), strict=strict,
                      allow_non_finite=not strict and flavor == "px4")
