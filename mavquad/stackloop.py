"""One axis of a flight stack's attitude loop as the stack runs it: a discrete-time model.

The design's plant (:mod:`mavquad.plant`) folds everything between ``u = -K x`` and the
airframe into one lag. A real stack runs, per axis, an angle P feeding a rate PID, with
filters where they sit, at its loop rate, in its loop order (``../shared/sitl/LOOPS.md``
maps PX4's and ArduPilot's; each element of :class:`AxisLoop` names the source it comes
from). This module holds that loop as one linear time-invariant recursion at the loop rate,
``x[k+1] = F x[k]``, and its closed-loop poles ``s = log(z) / T``.

One control step ``k`` (period ``T``), with the body ``theta`` (rad), ``omega`` (rad/s) and
the actuator's angular acceleration ``a`` (rad/s^2) sampled at ``k T``:

1. the measured rate passes the gyro low-pass, a second-order Butterworth biquad at the loop
   rate (bilinear transform, cutoff prewarped): ``omega_f``;
2. the angle loop's rate target ``w_t = P_angle (theta_sp - theta[k - d])``: the attitude
   ``d`` steps old, the loop order's delay;
3. the target low-pass (first order, ``alpha = T / (T + 1 / (2 pi f))``), the rate error
   ``e = w_t - omega_f``, the error low-pass;
4. the rate integral ``xi`` (``xi += T e``, before or after the step's output: the stack's
   order), the command ``c = g_rate (e + (I / P) xi)`` (rad/s^2: the rate P times the
   torque authority over the inertia), the output low-pass;
5. the command, held over the period, drives the actuator lag and the rigid body: exactly
   (zero-order hold of ``a' = (c - a) / tau``) or as PX4's SIH steps it at the loop rate:
   the lag by forward Euler, the rate from the new acceleration, the attitude from the old
   rate (``src/modules/simulation/simulator_sih/sih.cpp``).

With every element off and ``d = 0`` this is the design's own sampled loop
(:func:`mavquad.plant.closed_loop_poles` on that axis), pole for pole.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .errors import DesignInputError

__all__ = ["AxisLoop", "MotorModel", "loop_matrix", "loop_poles", "lowpass_alpha",
           "butterworth_biquad"]

MotorModel = Literal["zoh", "euler"]
#: Eigenvalues of F below this modulus are the delay line's and the filters' dead-beat
#: states (z = 0: infinitely fast), left out of the poles.
_Z_FLOOR = 1e-9


def lowpass_alpha(cutoff_hz: float, rate_hz: float) -> float:
    """The first-order low-pass ``y += alpha (x - y)`` of both stacks: ``alpha = T / (T +
    1 / (2 pi f))`` (PX4 ``AlphaFilter::setCutoffFreq``, ArduPilot
    ``calc_lowpass_alpha_dt``); 1 (no filter) for a cutoff of 0.

    >>> round(lowpass_alpha(20.0, 400.0), 6)
    0.239057
    """
    if cutoff_hz <= 0:
        return 1.0
    dt = 1.0 / rate_hz
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


def butterworth_biquad(cutoff_hz: float, rate_hz: float
                       ) -> tuple[tuple[float, float, float], tuple[float, float]]:
    """``(b0, b1, b2), (a1, a2)`` of the second-order Butterworth low-pass at ``rate_hz``
    (bilinear transform with the cutoff prewarped, as ``math::LowPassFilter2p`` and
    ArduPilot's ``LowPassFilter2p`` compute it): unit gain at 0 Hz.

    >>> (b0, b1, b2), (a1, a2) = butterworth_biquad(40.0, 250.0)
    >>> round((b0 + b1 + b2) / (1 + a1 + a2), 12)
    1.0
    """
    fr = rate_hz / cutoff_hz
    ohm = math.tan(math.pi / fr)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0), (2.0 * (ohm * ohm - 1.0) / c,
                                (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c)


@dataclass(frozen=True)
class AxisLoop:
    """What one axis of a stack's loop runs between its gains and the airframe.

    Parameters
    ----------
    rate_hz : float
        The attitude and rate loops' rate, Hz (PX4 SIH 250; ArduPilot ``SCHED_LOOP_RATE``
        400).
    gyro_lp_hz : float
        Second-order low-pass on the measured rate the rate loop uses, Hz (0: none; PX4
        ``IMU_GYRO_CUTOFF``, ArduPilot ``INS_GYRO_FILTER``).
    target_lp_hz : float
        First-order low-pass on the rate target, Hz (0: none; ArduPilot ``ATC_RAT_*_FLTT``).
    error_lp_hz : float
        First-order low-pass on the rate error, Hz (0: none; ArduPilot ``ATC_RAT_*_FLTE``).
    output_lp_hz : float
        First-order low-pass on the command, Hz (0: none; PX4 ``MC_YAW_TQ_CUTOFF`` on yaw).
    i_over_p_1_s : float
        Rate integral gain over rate P, 1/s (PX4 ``MC_*RATE_I`` / ``_P``, ArduPilot
        ``ATC_RAT_*_I`` / ``_P``).
    integrate_first : bool
        The integral takes this step's error before the output is formed (ArduPilot's
        ``AC_PID::update_all``) rather than after (PX4's ``RateControl::update``).
    angle_delay_steps : int
        Steps by which the attitude the rate target is computed from is older than the
        rate the rate loop measures (the loop order).
    motor : {"zoh", "euler"}
        The actuator lag exactly under a zero-order hold, or as PX4's SIH steps it at the
        loop rate: ``a += T / tau (c - a)``, ``omega += T (a - drag omega)``, ``theta += T
        omega_old``.
    drag_1_s : float
        Angular damper over the inertia, 1/s: ``omega' = a - drag omega`` (PX4 SIH's
        ``SIH_KDW / I``, ``sih.cpp``'s ``_Ma_B``); "euler" only.
    """

    rate_hz: float
    gyro_lp_hz: float = 0.0
    target_lp_hz: float = 0.0
    error_lp_hz: float = 0.0
    output_lp_hz: float = 0.0
    i_over_p_1_s: float = 0.0
    integrate_first: bool = False
    angle_delay_steps: int = 0
    motor: MotorModel = "zoh"
    drag_1_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise DesignInputError(f"loop rate must be positive, got {self.rate_hz}")
        for name in ("gyro_lp_hz", "target_lp_hz", "error_lp_hz", "output_lp_hz",
                     "i_over_p_1_s", "drag_1_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise DesignInputError(f"{name} must be finite and >= 0, got {v}")
        nyquist = self.rate_hz / 2
        if self.gyro_lp_hz >= nyquist:
            raise DesignInputError(f"gyro low-pass {self.gyro_lp_hz:g} Hz must lie below the "
                                   f"loop's Nyquist rate {nyquist:g} Hz")
        if isinstance(self.angle_delay_steps, bool) or not isinstance(
                self.angle_delay_steps, int) or self.angle_delay_steps < 0:
            raise DesignInputError(f"angle_delay_steps must be a whole number >= 0, got "
                                   f"{self.angle_delay_steps!r}")
        if self.motor not in ("zoh", "euler"):
            raise DesignInputError(f"motor must be 'zoh' or 'euler', got {self.motor!r}")
        if self.drag_1_s and self.motor != "euler":
            raise DesignInputError("an angular damper is modelled with the Euler-stepped "
                                   "motor (PX4 SIH's) only")

    @property
    def period_s(self) -> float:
        """The loop period ``T``, s."""
        return 1.0 / self.rate_hz


def loop_matrix(loop: AxisLoop, g_angle_1_s2: float, g_rate_1_s: float, lag_s: float
                ) -> NDArray[np.float64]:
    """``F`` of ``x[k+1] = F x[k]`` for the axis at rest (setpoint 0).

    Parameters
    ----------
    loop : AxisLoop
        The stack's loop on this axis.
    g_angle_1_s2, g_rate_1_s : float
        The loop gains ``b k_angle`` (1/s^2) and ``b k_rate`` (1/s): angle P is their ratio.
    lag_s : float
        The actuator lag ``tau``, s (> 0).

    Returns
    -------
    numpy.ndarray
        Square; states ``theta, omega, a``, then the gyro biquad's two, the delay line, the
        target and error filters, the integral and the output filter, those the loop has.
    """
    if not (lag_s > 0 and math.isfinite(lag_s)):
        raise DesignInputError(f"actuator lag must be positive, got {lag_s}")
    if not (g_rate_1_s > 0 and math.isfinite(g_rate_1_s) and math.isfinite(g_angle_1_s2)):
        raise DesignInputError(f"loop gains must be finite with g_rate > 0, got "
                               f"{g_angle_1_s2}, {g_rate_1_s}")
    t = loop.period_s
    names = ["theta", "omega", "a"]
    if loop.gyro_lp_hz > 0:
        names += ["s1", "s2"]
    names += [f"d{j}" for j in range(1, loop.angle_delay_steps + 1)]
    for flag, name in ((loop.target_lp_hz > 0, "wtf"), (loop.error_lp_hz > 0, "ef"),
                       (loop.i_over_p_1_s > 0, "xi"), (loop.output_lp_hz > 0, "cf")):
        if flag:
            names.append(name)
    ix = {n: i for i, n in enumerate(names)}
    n = len(names)

    def unit(name: str) -> NDArray[np.float64]:
        r = np.zeros(n)
        r[ix[name]] = 1.0
        return r

    f = np.zeros((n, n))
    theta, omega = unit("theta"), unit("omega")
    if loop.gyro_lp_hz > 0:
        (b0, b1, b2), (a1, a2) = butterworth_biquad(loop.gyro_lp_hz, loop.rate_hz)
        omega_f = b0 * omega + unit("s1")
        f[ix["s1"]] = b1 * omega - a1 * omega_f + unit("s2")
        f[ix["s2"]] = b2 * omega - a2 * omega_f
    else:
        omega_f = omega
    d = loop.angle_delay_steps
    theta_old = unit(f"d{d}") if d else theta
    for j in range(1, d + 1):
        f[ix[f"d{j}"]] = theta if j == 1 else unit(f"d{j - 1}")
    w_t = -(g_angle_1_s2 / g_rate_1_s) * theta_old
    if loop.target_lp_hz > 0:
        al = lowpass_alpha(loop.target_lp_hz, loop.rate_hz)
        w_t = (1 - al) * unit("wtf") + al * w_t
        f[ix["wtf"]] = w_t
    e = w_t - omega_f
    if loop.error_lp_hz > 0:
        al = lowpass_alpha(loop.error_lp_hz, loop.rate_hz)
        e = (1 - al) * unit("ef") + al * e
        f[ix["ef"]] = e
    c = e.copy()
    if loop.i_over_p_1_s > 0:
        xi_next = unit("xi") + t * e
        f[ix["xi"]] = xi_next
        c = c + loop.i_over_p_1_s * (xi_next if loop.integrate_first else unit("xi"))
    c = g_rate_1_s * c
    if loop.output_lp_hz > 0:
        al = lowpass_alpha(loop.output_lp_hz, loop.rate_hz)
        c = (1 - al) * unit("cf") + al * c
        f[ix["cf"]] = c
    body = [ix["theta"], ix["omega"], ix["a"]]
    if loop.motor == "zoh":
        # here, not at import: the fit's module imports scipy, and `check-log` on a bad file
        # answers before any heavy import (tests/test_cli_imports.py)
        from .axisfit import axis_transition

        phi, gam = axis_transition(lag_s, t)
        for r in range(3):
            f[body[r]] = phi[r, 0] * theta + phi[r, 1] * omega + phi[r, 2] * unit("a") \
                + gam[r, 0] * c
    else:  # SIH's step (simulator_sih/sih.cpp): the motors by forward Euler, the torque
        # from the new motor values, then the attitude and the rate each from the old rate
        k = t / lag_s
        a_next = (1 - k) * unit("a") + k * c
        f[ix["a"]] = a_next
        f[ix["omega"]] = (1 - t * loop.drag_1_s) * omega + t * a_next
        f[ix["theta"]] = theta + t * omega
    return f


def loop_poles(loop: AxisLoop, g_angle_1_s2: float, g_rate_1_s: float, lag_s: float
               ) -> NDArray[np.complex128]:
    """The closed-loop poles of the axis, ``s = log(z) / T`` (rad/s), sorted by real part
    then imaginary part; the dead-beat states (``z = 0``) left out.

    Examples
    --------
    >>> p = loop_poles(AxisLoop(250.0), 25.6, 11.3, 0.02)
    >>> round(float(p[-1].real), 3)
    -3.019
    """
    z = np.linalg.eigvals(loop_matrix(loop, g_angle_1_s2, g_rate_1_s, lag_s)).astype(complex)
    z = z[np.abs(z) > _Z_FLOOR]
    s = np.log(z) / loop.period_s
    return np.asarray(sorted(s, key=lambda v: (v.real, v.imag)), dtype=complex)
