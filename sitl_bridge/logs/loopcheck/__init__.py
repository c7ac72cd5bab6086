"""Each element of a stack's attitude loop, checked open-loop against the stack's own log.

The loop model (:class:`mavquad.stackloop.AxisLoop`, filled for PX4 by
:mod:`mavquad.stockloop`) assumes, per axis, a chain of elements: a gyro low-pass, a rate
PID with its filters, an output low-pass, an angle P and a loop order. Where the stack logs
both sides of an element, the logged input goes through the element as the stack's source
computes it, with the log's own parameters, and the prediction is compared with the logged
output. Each :class:`ElementCheck` gives the normalised residual (rms residual / rms
output), the parameter fitted from the data beside the logged one, and a verdict.

PX4 v1.17 (ULog, SDLOG_PROFILE's high-rate topics; SIH lockstep at 250 Hz):

* gyro low-pass ``IMU_GYRO_CUTOFF``: ``sensor_gyro`` is logged at 1 Hz only, so the raw
  input is ``sensor_combined.gyro_rad``, VehicleIMU's trapezoidal integral
  (``src/modules/sensors/Integrator.hpp``) ``(g[k] + g[k-1]) / 2`` when one gyro sample
  makes one integral (``gyro_integral_dt``, checked). The Butterworth numerator
  ``b0 (1 + z^-1)^2`` holds that average: ``biquad(g) = 2 b0 (1 + z^-1) / A(z)`` of it,
  exactly. Output ``vehicle_angular_velocity.xyz``, less ``estimator_sensor_bias``.
* rate controller: ``K (P e + I int e - D xyz_derivative) + FF sp``, ``e = sp - rate``, the
  yaw torque through ``MC_YAW_TQ_CUTOFF``'s first-order low-pass; the integral is
  ``rate_ctrl_status`` (50 Hz) carried forward by the increments.
* angle P: PX4's quaternion law (reduced attitude, yaw weight, yaw feed-forward) from the
  attitude and its setpoint to ``vehicle_rates_setpoint``.
* loop order: the attitude sample each rate setpoint used, plus the rate setpoint each
  torque used, in steps (``AxisLoop.angle_delay_steps``).

ArduPilot 4.7 (DataFlash, ``LOG_BITMASK`` ATTITUDE_FAST and PID; 400 Hz):
``PIDR/PIDP/PIDY`` against ``RATE`` and ``ANG`` (``AC_PID::update_all``): the target
low-pass ``FLTT`` on the previous tick's ``RATE.*Des``, the error low-pass ``FLTE``,
``P = kP Err``, the integral (this tick's error, before the output), the D term, the angle
loop (``sqrt_controller`` on the thrust-vector / heading error) and the loop order; the gyro
low-pass ``INS_GYRO_FILTER`` from the raw gyro (``GYR``, ``LOG_BITMASK`` bit 19) to
``PIDx.Act``; IMU logs only the filtered gyro, at 25 Hz.

Lockstep stamps every topic of a step with one time, so "before" means an earlier step.
PX4's work queues do not always run in one order within a step: a step that another order
explains at least :data:`_RACE_GAIN` times better is scored with it, and counted in the note.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ...errors import LogFormatError
from ..detect import FORMAT_NAMES, detect_format
from .ardupilot import _check_ardupilot
from .common import (
    EXPLAINED,
    FIT_TOLERANCE,
    NOT_CHECKABLE,
    NOT_EXPLAINED,
    RESIDUAL_MAX,
    ElementCheck,
)
from .px4 import _check_px4

__all__ = ["ElementCheck", "check_loop_elements", "RESIDUAL_MAX", "FIT_TOLERANCE",
           "EXPLAINED", "NOT_EXPLAINED", "NOT_CHECKABLE"]


def check_loop_elements(path: str | Path, *, params: Mapping[str, float] | None = None
                        ) -> list[ElementCheck]:
    """Check, open-loop, each element of the loop that the log shows both sides of, against
    the stack's own computation with the log's parameters.

    Parameters
    ----------
    path : str or pathlib.Path
        A PX4 ULog (the high-rate topics, ``SDLOG_PROFILE`` bit 16) or an ArduPilot
        DataFlash log (``LOG_BITMASK`` ATTITUDE_FAST and PID; bit 19 for the gyro filter),
        recognised by content.
    params : mapping of str to float, optional
        Parameters that replace the log's own (the stack's names and units), e.g. to see a
        check flag a parameter other than the one that flew.

    Returns
    -------
    list of ElementCheck
        Per element and axis, from the gyro to the loop order; an element the log cannot
        show is ``"not checkable"``, its note saying why.

    Raises
    ------
    LogFormatError
        The file is unreadable, or neither a ULog nor a DataFlash log.
    LogError
        The log has none of the topics (or records) any element needs; the message names
        the missing ones.

    Examples
    --------
    >>> check_loop_elements("no-such.ulg")
    Traceback (most recent call last):
    ...
    sitl_bridge.errors.LogFormatError: no-such.ulg: cannot read: No such file or directory
    """
    p = Path(path)
    fmt = detect_format(p)
    if fmt == "ulog":
        return _check_px4(p, params)
    if fmt == "dataflash":
        return _check_ardupilot(p, params)
    raise LogFormatError(f"{p}: a {FORMAT_NAMES[fmt]} holds none of a stack's own loop "
                         f"signals; give the PX4 ULog or the ArduPilot DataFlash log")
