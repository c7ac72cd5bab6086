"""K <-> flight-stack attitude/rate parameters (the exact linear mapping).

With the paper's convention ``u = -K x`` (u in N of differential thrust, b = l / I), the
torque is ``arm_m * u``. A cascade with I = D = FF = 0 (K = 1) gives
``torque = tmax * P_rate * (P_angle * (0 - angle) - rate)``, so per axis

    P_angle = k_angle / k_rate          (1/s)
    P_rate  = arm_m * k_rate / tmax     (normalized torque per rad/s)

and back: ``k_rate = P_rate * tmax / arm_m``, ``k_angle = P_angle * k_rate``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mavquad.airframe import Airframe

from .params import Flavor

__all__ = ["k_to_params", "params_to_k", "AXIS_NAMES"]

AXIS_NAMES = {
    "px4": (("MC_ROLL_P", "MC_ROLLRATE"), ("MC_PITCH_P", "MC_PITCHRATE"),
            ("MC_YAW_P", "MC_YAWRATE")),
    "ardupilot": (("ATC_ANG_RLL_P", "ATC_RAT_RLL"), ("ATC_ANG_PIT_P", "ATC_RAT_PIT"),
                  ("ATC_ANG_YAW_P", "ATC_RAT_YAW")),
}
#: ArduPilot's ATC_RAT_*_I has a documented minimum of 0.01; the closest to "no I term".
_AP_MIN_I = 0.01


def k_to_params(k: ArrayLike, airframe: Airframe, flavor: Flavor) -> dict[str, float]:
    """Flight-stack parameters that make the cascade reproduce ``u = -K x`` (linear regime).

    Parameters
    ----------
    k : array_like, shape (3, 6)
        Decoupled gains as in (9): row i holds (k_angle, k_rate) at columns 2i, 2i+1.
    airframe : Airframe
        Arm length and torque authority.
    flavor : {"px4", "ardupilot"}
        Which parameter names.
    """
    km = np.asarray(k, dtype=float)
    tmax = airframe.max_torque_nm
    out: dict[str, float] = {}
    for i, (angle_name, rate_prefix) in enumerate(AXIS_NAMES[flavor]):
        k_angle, k_rate = float(km[i, 2 * i]), float(km[i, 2 * i + 1])
        if k_rate == 0:
            raise ValueError(f"axis {i}: k_rate = 0 has no cascade equivalent")
        out[angle_name] = k_angle / k_rate
        prefix = rate_prefix.replace("RATE", "RATE_") if flavor == "px4" else rate_prefix + "_"
        out[prefix + "P"] = airframe.arm_m * k_rate / tmax[i]
        out[prefix + "D"] = 0.0
        out[prefix + "FF"] = 0.0
        if flavor == "px4":
            out[prefix + "I"] = 0.0
            out[prefix + "K"] = 1.0
        else:
            out[prefix + "I"] = _AP_MIN_I
    if flavor == "px4":
        out["MC_YAW_WEIGHT"] = 1.0  # PX4 divides MC_YAW_P by the weight: no effect when linear
    return out


def params_to_k(params: dict[str, float], airframe: Airframe, flavor: Flavor) -> np.ndarray:
    """The K (3x6) a set of parameters flies, in the linear regime (I, D, FF ignored)."""
    tmax = airframe.max_torque_nm
    k = np.zeros((3, 6))
    for i, (angle_name, rate_prefix) in enumerate(AXIS_NAMES[flavor]):
        prefix = rate_prefix.replace("RATE", "RATE_") if flavor == "px4" else rate_prefix + "_"
        gain_k = params.get(prefix + "K", 1.0) if flavor == "px4" else 1.0
        k_rate = gain_k * params[prefix + "P"] * tmax[i] / airframe.arm_m
        k[i, 2 * i] = params[angle_name] * k_rate
        k[i, 2 * i + 1] = k_rate
    return k
