"""Documented ranges of the flight stacks' cascade gains, as design constraints.

A decoupled K maps onto a stack's angle P (``k_angle / k_rate``, 1/s) and rate P
(``arm * k_rate / tmax``, normalized torque per rad/s) per axis (see ``sitl_bridge.params.gains``).
A stack documents a range for each; a design meant for that stack can be asked to stay in
them (``mavquad design --stack ardupilot``), and when a desired pole cannot be retained
within them the design says which parameter it would need and where.

Sources: ArduPilot Copter parameter documentation (ATC_ANG_*_P 3-12, ATC_RAT_RLL/PIT_P
0.01-0.5, ATC_RAT_YAW_P 0.1-2.5); PX4 parameter reference (MC_ROLL_P / MC_PITCH_P 0-12,
MC_YAW_P 0-5, MC_*RATE_P as served by ``sitl_bridge.params.definitions``). ``tests/test_stacks.py``
checks them against the bridge's parameter server.
"""

from __future__ import annotations

from dataclasses import dataclass

from .airframe import Airframe
from .errors import DesignInputError

__all__ = ["CascadeLimits", "STACK_LIMITS", "stack_limits"]


@dataclass(frozen=True)
class CascadeLimits:
    """Per-axis documented ranges (roll, pitch, yaw) of a stack's angle P and rate P.

    Parameters
    ----------
    stack : str
        Name for messages ("ArduPilot", "PX4").
    angle_p : tuple of (name, lo, hi)
        Angle P parameter per axis and its range, 1/s.
    rate_p : tuple of (name, lo, hi)
        Rate P parameter per axis and its range, normalized torque per rad/s.
    """

    stack: str
    angle_p: tuple[tuple[str, float, float], ...]
    rate_p: tuple[tuple[str, float, float], ...]

    def violation(self, axis: int, k_angle: float, k_rate: float, airframe: Airframe) -> str:
        """Why gains (N/rad, N s/rad) on ``axis`` (0 roll, 1 pitch, 2 yaw) leave the ranges,
        or "" when they fit."""
        if k_rate == 0:
            return f"{self.rate_p[axis][0]} would be 0"
        p_angle = k_angle / k_rate
        p_rate = airframe.arm_m * k_rate / airframe.max_torque_nm[axis]
        for (name, lo, hi), value, unit in ((self.angle_p[axis], p_angle, "1/s"),
                                            (self.rate_p[axis], p_rate, "per rad/s")):
            if not lo <= value <= hi:
                return (f"needs {name} = {value:.4g} {unit}, outside {self.stack}'s documented "
                        f"[{lo:g}, {hi:g}]")
        return ""


STACK_LIMITS = {
    "ardupilot": CascadeLimits(
        "ArduPilot",
        (("ATC_ANG_RLL_P", 3.0, 12.0), ("ATC_ANG_PIT_P", 3.0, 12.0), ("ATC_ANG_YAW_P", 3.0, 12.0)),
        (("ATC_RAT_RLL_P", 0.01, 0.5), ("ATC_RAT_PIT_P", 0.01, 0.5), ("ATC_RAT_YAW_P", 0.1, 2.5))),
    "px4": CascadeLimits(
        "PX4",
        (("MC_ROLL_P", 0.0, 12.0), ("MC_PITCH_P", 0.0, 12.0), ("MC_YAW_P", 0.0, 5.0)),
        (("MC_ROLLRATE_P", 0.01, 0.5), ("MC_PITCHRATE_P", 0.01, 0.6),
         ("MC_YAWRATE_P", 0.0, 0.6))),
}


def stack_limits(name: str) -> CascadeLimits:
    """The documented ranges of ``name`` ("ardupilot" or "px4").

    Parameters
    ----------
    name : str
        The stack.

    Returns
    -------
    CascadeLimits
        Its documented angle-P and rate-P ranges per axis.

    Raises
    ------
    DesignInputError
        An unknown stack.
    """
    try:
        return STACK_LIMITS[name]
    except KeyError:
        raise DesignInputError(f"unknown stack {name!r}; use one of "
                               f"{', '.join(sorted(STACK_LIMITS))}") from None
