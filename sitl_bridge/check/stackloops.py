"""Each real stack's attitude loop as a model, filled from its parameters.

Used by the prediction of a real-stack check (:mod:`.cascadecheck`), for the flights that
``sitl-bridge autopilot`` flies and for the logs ``check-log`` reads alike.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from mavquad.stackloop import AxisLoop, lowpass_alpha
from mavquad.stockloop import LOOP_RATE_HZ, STOCK_SETTINGS, stack_loop

from ..link.flavors import Flavor
from ..params.gains import AXIS_NAMES
from .stepid import LoopModel

__all__ = ["FILTER_PARAMS", "SIH_RATE_HZ", "loop_models", "stack_loops"]

#: PX4 SIH's step: its 250 Hz loop (IMU_INTEG_RATE 250 in SITL: simulator_sih/sih.cpp).
SIH_RATE_HZ = LOOP_RATE_HZ["px4"]


#: Loop parameters read from the vehicle after the upload: the filters each stack's rate
#: loop runs with (PX4's gyro and yaw-torque low-passes, ArduPilot's gyro low-pass and
#: per-axis rate-target filters) and, on PX4, SIH's physics, which its loop model needs.
FILTER_PARAMS = {"px4": ("IMU_GYRO_CUTOFF", "MC_YAW_TQ_CUTOFF", "SIH_T_TAU", "SIH_KDW",
                         "SIH_IXX", "SIH_IYY", "SIH_IZZ"),
                 "ardupilot": ("INS_GYRO_FILTER", "ATC_RAT_RLL_FLTT", "ATC_RAT_PIT_FLTT",
                               "ATC_RAT_YAW_FLTT")}


def loop_models(stack: Flavor, values: Mapping[str, float]) -> dict[int, LoopModel]:
    """What each axis' real loop adds to the design's (K, the actuator lag): the rate
    integral I / P where the stack flies one (ArduPilot's ATC_RAT_*_I cannot go below 0.01
    within its documented range; PX4's export has I = 0).

    PX4's yaw torque low-pass is in the fit (:func:`_yaw_output_hz`): its pole sits among
    the dominant ones. The gyro and target filters (:data:`FILTER_PARAMS`) are read and
    recorded but not in the fit, as measured (docs/stacks.md, "Each stack's loop as it
    runs"): on PX4 SIH the
    40 Hz IMU_GYRO_CUTOFF in the model makes the fitted gains 8 % lower than the uploaded
    ones and the prediction worse; on ArduPilot, INS_GYRO_FILTER and ATC_RAT_*_FLTT (20 Hz)
    in the model fit roll and pitch better (residual 2.6x smaller, gains the uploaded ones
    to 1 %) but move the predicted dominant pitch pole 0.07 and the yaw pair 0.09 from the
    identified ones, where the model without them predicts both to 0.02.
    """
    out = {}
    for axis, (_angle, prefix) in enumerate(AXIS_NAMES[stack]):
        p, i = values.get(prefix + "P", 0.0), values.get(prefix + "I", 0.0)
        out_hz = _yaw_output_hz(values) if stack == "px4" and axis == 2 else 0.0
        out[axis] = LoopModel(i_over_p_1_s=i / p if p > 0 else 0.0, output_lp_hz=out_hz,
                              drag_1_s=_sih_drag(values, axis) if stack == "px4" else 0.0)
    return out


def _sih_drag(values: Mapping[str, float], axis: int) -> float:
    """PX4 SIH's angular damper over the axis' inertia (SIH_KDW / SIH_I**), 1/s; 0 where
    the parameters are absent (a vehicle that is not SIH)."""
    kdw = float(values.get("SIH_KDW", 0.0))
    inertia = float(values.get(("SIH_IXX", "SIH_IYY", "SIH_IZZ")[axis], 0.0))
    return kdw / inertia if kdw > 0 and inertia > 0 else 0.0


def _yaw_output_hz(values: Mapping[str, float]) -> float:
    """PX4's yaw torque low-pass (MC_YAW_TQ_CUTOFF, its stock value where absent) as the
    continuous fit's one pole: the discrete filter's own, ``-ln(1 - alpha) / T`` at SIH's
    250 Hz (1.951 Hz for the stock 2 Hz), not ``2 pi f``.

    Measured on a stock-configuration flight of a stack design (docs/stacks.md): without
    the filter in the fit, yaw was identified 0.19 from the pair its model predicts
    (INCONCLUSIVE); with it at 2 Hz, 0.024; at 1.951 Hz, 0.019.
    """
    cutoff = float(values.get("MC_YAW_TQ_CUTOFF", STOCK_SETTINGS["px4"]["MC_YAW_TQ_CUTOFF"]))
    if cutoff <= 0:
        return 0.0
    alpha = lowpass_alpha(cutoff, SIH_RATE_HZ)
    return -math.log(1.0 - alpha) * SIH_RATE_HZ / (2.0 * math.pi)


def stack_loops(stack: Flavor, values: Mapping[str, float]
                ) -> dict[int, tuple[AxisLoop, float]] | None:
    """Each axis' loop as the stack runs it (:mod:`mavquad.stockloop`, the model a stack
    design is made for) with the actuator lag it flies, where that model has been shown to
    explain flights; None elsewhere (the check then predicts with :func:`loop_models`'s
    lumped cascade).

    PX4 with its SIH simulator (``SIH_T_TAU`` among the parameters): the IMU_GYRO_CUTOFF
    biquad at SIH's 250 Hz, ``MC_YAW_TQ_CUTOFF`` on yaw, the rate integral after the output
    (``rate_control.cpp``), SIH's Euler-stepped motors with ``SIH_T_TAU``, each at the value
    in ``values`` (the stock one where absent). On an autopilot flight of
    logs/design-px4.json it put pitch, yaw and roll 0.008, 0.008 and 0.06 from the
    identified poles, where the lumped cascade is 0.036, 0.022 and 1.34 off (docs/stacks.md,
    "Each stack's loop as it runs"). ArduPilot's loop with its filters is 0.07-0.11 off and
    not yet understood: None.
    """
    if stack != "px4" or "SIH_T_TAU" not in values:
        return None
    lag = float(values["SIH_T_TAU"])
    if not lag > 0:
        return None
    loop = stack_loop("px4", values)
    out = {}
    for axis, (_angle, prefix) in enumerate(AXIS_NAMES[stack]):
        p, i = values.get(prefix + "P", 0.0), values.get(prefix + "I", 0.0)
        out[axis] = (loop.axis_loop(axis, i / p if p > 0 else 0.0, _sih_drag(values, axis)),
                     lag)
    return out
