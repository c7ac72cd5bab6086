"""K <-> flight-stack attitude/rate parameters (the exact linear mapping) and range checks.

With the paper's convention ``u = -K x`` (u in N of differential thrust, b = l / I), the
torque is ``arm_m * u``. A cascade with I = D = FF = 0 (K = 1) gives
``torque = tmax * P_rate * (P_angle * (0 - angle) - rate)``, so per axis

    P_angle = k_angle / k_rate          (1/s)
    P_rate  = arm_m * k_rate / tmax     (normalized torque per rad/s)

and back: ``k_rate = P_rate * K * tmax / arm_m``, ``k_angle = P_angle * k_rate``.

``MC_YAW_WEIGHT`` is not written: PX4 divides ``MC_YAW_P`` by the weight before weighting
the yaw error, so in the linear regime the weight has no effect and the vehicle keeps its
own (it matters only for large, reduced-attitude errors). ArduPilot's ``ATC_RAT_*_I`` has a
documented minimum of 0.01, so it is set to 0.01, not 0: a slow integral the linear mapping
does not include (reported).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavquad.airframe import Airframe
from mavquad.design import LoadedDesign

from ..link.flavors import REAL32, Flavor
from .definitions import definitions
from .files import ParamFile
from .loopsettings import written_settings

__all__ = ["k_to_params", "params_to_k", "AXIS_NAMES", "RangeIssue", "check_ranges",
           "PARAM_UNITS", "export_paramfile"]

AXIS_NAMES = {
    "px4": (("MC_ROLL_P", "MC_ROLLRATE_"), ("MC_PITCH_P", "MC_PITCHRATE_"),
            ("MC_YAW_P", "MC_YAWRATE_")),
    "ardupilot": (("ATC_ANG_RLL_P", "ATC_RAT_RLL_"), ("ATC_ANG_PIT_P", "ATC_RAT_PIT_"),
                  ("ATC_ANG_YAW_P", "ATC_RAT_YAW_")),
}
_AXES = ("roll", "pitch", "yaw")
#: ArduPilot's ATC_RAT_*_I documented minimum: the closest to "no I term".
AP_MIN_I = 0.01
#: Units of what we write, for files and tables.
PARAM_UNITS = {"P_angle": "1/s", "P_rate": "normalized torque per rad/s", "I": "1/s per rad/s",
               "D": "s per rad/s", "FF": "per rad/s", "K": "1"}


def k_to_params(k: ArrayLike, airframe: Airframe, flavor: Flavor) -> dict[str, float]:
    """Flight-stack parameters that make the cascade reproduce ``u = -K x`` (linear regime).

    Parameters
    ----------
    k : array_like, shape (3, 6)
        Decoupled gains as in (9): row i holds (k_angle, k_rate) at columns 2i, 2i+1,
        N per rad and N per rad/s.
    airframe : Airframe
        Arm length (m) and torque authority (N m).
    flavor : {"px4", "ardupilot"}
        Which parameter names.

    Returns
    -------
    dict
        Parameter name -> value, in axis order.
    """
    km = np.asarray(k, dtype=float)
    if km.shape != (3, 6):
        raise ValueError(f"K must be 3x6, got {km.shape}")
    tmax = airframe.max_torque_nm
    out: dict[str, float] = {}
    for i, (angle_name, prefix) in enumerate(AXIS_NAMES[flavor]):
        k_angle, k_rate = float(km[i, 2 * i]), float(km[i, 2 * i + 1])
        if k_rate <= 0:
            raise ValueError(f"{_AXES[i]} axis: k_rate = {k_rate} has no cascade equivalent "
                             "(the rate gain must be positive)")
        out[angle_name] = k_angle / k_rate
        out[prefix + "P"] = airframe.arm_m * k_rate / tmax[i]
        out[prefix + "I"] = 0.0 if flavor == "px4" else AP_MIN_I
        out[prefix + "D"] = 0.0
        out[prefix + "FF"] = 0.0
        if flavor == "px4":
            out[prefix + "K"] = 1.0
    return out


def params_to_k(params: dict[str, float], airframe: Airframe, flavor: Flavor
                ) -> NDArray[np.float64]:
    """The K (3x6) a set of parameters flies in the linear regime (I, D, FF ignored)."""
    tmax = airframe.max_torque_nm
    k = np.zeros((3, 6))
    for i, (angle_name, prefix) in enumerate(AXIS_NAMES[flavor]):
        gain_k = params.get(prefix + "K", 1.0) if flavor == "px4" else 1.0
        k_rate = gain_k * params[prefix + "P"] * tmax[i] / airframe.arm_m
        k[i, 2 * i] = params[angle_name] * k_rate
        k[i, 2 * i + 1] = k_rate
    return k


@dataclass(frozen=True)
class RangeIssue:
    """A produced value outside the flight stack's documented range, and why."""

    name: str
    value: float
    lo: float | None
    hi: float | None
    cause: str

    def __str__(self) -> str:
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{self.name} = {self.value:.6g} outside [{lo}, {hi}]: {self.cause}"


def check_ranges(params: dict[str, float], airframe: Airframe, flavor: Flavor
                 ) -> list[RangeIssue]:
    """Every value outside its documented range, with what in the airframe or design causes it."""
    defs = {d.name: d for d in definitions(flavor)}
    issues = []
    tmax = airframe.max_torque_nm
    for name, value in params.items():
        d = defs.get(name)
        if d is None or not d.check(value):
            continue
        cause = "set by the design"
        for i, (angle_name, prefix) in enumerate(AXIS_NAMES[flavor]):
            k_rate_name, k_angle_name = f"k{2 * i + 2}", f"k{2 * i + 1}"
            if name == angle_name:
                cause = (f"{_AXES[i]} P_angle = {k_angle_name} / {k_rate_name} is the product "
                         f"over the sum of the {_AXES[i]} axis' two closed-loop poles: the poles "
                         "the design puts on that axis set it")
            elif name == prefix + "P":
                need = [value * tmax[i] / b for b in (d.lo, d.hi) if b]
                cause = (f"{_AXES[i]} P_rate = arm_m * {k_rate_name} / max_torque_"
                         f"{_AXES[i]}_nm = {airframe.arm_m:g} m x {k_rate_name} / "
                         f"{tmax[i]:g} N m; the airframe's max torque (or the design's "
                         f"{k_rate_name}) would have to change, e.g. max_torque_{_AXES[i]}_nm "
                         f"in [{min(need):.3g}, {max(need):.3g}] N m" if need else
                         f"{_AXES[i]} P_rate is set by arm_m, {k_rate_name} and the max torque")
        issues.append(RangeIssue(name, value, d.lo, d.hi, cause))
    return issues


def export_paramfile(design: LoadedDesign, flavor: Flavor, tool_version: str
                     ) -> tuple[ParamFile, list[RangeIssue]]:
    """A design's parameters as a parameter file with its identity in the header, and the
    values outside the flight stack's ranges (the file holds them regardless)."""
    from mavquad.design import design_hash

    params = k_to_params(design.k, design.airframe, flavor)
    issues = check_ranges(params, design.airframe, flavor)
    af = design.airframe
    pf = ParamFile(comments=[
        f"mavquad design sha256: {design_hash(design.doc)}",
        f"mavquad tool version: {design.doc.get('tool_version', '?')} (design), "
        f"sitl-bridge {tool_version} (export)",
        f"flavor: {flavor}",
        f"airframe: {af.name}, arm {af.arm_m:g} m, max torque {af.max_torque_roll_nm:g} / "
        f"{af.max_torque_pitch_nm:g} / {af.max_torque_yaw_nm:g} N m",
        "mapping: P_angle = k_angle / k_rate (1/s); P_rate = arm * k_rate / max torque "
        "(normalized torque per rad/s); I = D = FF = 0" + ("" if flavor == "px4" else
                                                          " (ArduPilot I at its minimum 0.01)"),
        f"range issues: {len(issues)}" + "".join(f"; {i.name}" for i in issues),
    ])
    for name, value in params.items():
        pf.values[name] = value
        pf.types[name] = REAL32
    loop = written_settings(flavor, design.stack_loop)
    what = ("loop settings the design was made for" if design.stack_loop is not None
            else "loop settings the design assumes (stock values differ)")
    pf.comments.insert(-1, f"{what}: "
                       + "; ".join(f"{s.name} {s.assumed:g} (stock {s.stock:g})"
                                   for s in loop.values()))
    for s in loop.values():
        pf.values[s.name] = s.assumed
        pf.types[s.name] = s.ptype
    return pf, issues
